"""The model store and the `vinci models` commands."""

from __future__ import annotations

import json
import urllib.error

import numpy as np
import pytest
import torch

from vinci_cli import folders
from vinci_cli.cli import app
from vinci_cli.errors import (
    InputError,
    ModelFormatError,
    ModelNotFoundError,
    NotBuiltError,
    VinciError,
)
from vinci_cli.model import store
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.model.sketch_rnn_js import write_gen_json

SKETCH = np.array([[5, 3, 0], [10, -4, 0], [2, 8, 1], [-7, 1, 0], [3, 3, 1]], np.float32)


@pytest.fixture
def gen_file(tmp_path):
    """A small valid .gen.json (a random unconditional decoder)."""
    model = SketchRNN(
        SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False, scale_factor=7.0),
        generator=torch.Generator().manual_seed(0),
    )
    return write_gen_json(model, tmp_path / "src" / "cat.gen.json", name="cat")


def _entries():
    root = store.models_dir()
    # the store's lock file stays (removing a flock'ed file would race a second writer)
    return (sorted(p.name for p in root.iterdir() if p.name != folders.LOCK_FILE)
            if root.is_dir() else [])


def test_home_follows_vinci_home(tmp_path, monkeypatch):
    monkeypatch.setenv("VINCI_HOME", str(tmp_path / "h"))
    assert store.models_dir() == tmp_path / "h" / "models"
    monkeypatch.delenv("VINCI_HOME")
    assert "vinci" in str(store.home()).lower()


def test_import_list_load(gen_file):
    info = store.import_model(gen_file)
    assert info.name == "cat" and info.kind == "decoder" and info.dec_rnn_size == 8
    assert [i.name for i in store.list_models() if i.name != "default"] == ["cat"]
    by_name = store.load_model("cat")
    by_dir = store.load_model(store.models_dir() / "cat")
    by_file = store.load_model(gen_file)
    scores = sketch_nll([by_name, by_dir, by_file], [SKETCH])
    assert scores[0, 0] == pytest.approx(scores[1, 0]) == pytest.approx(scores[2, 0])
    with pytest.raises(InputError, match="already in the store"):
        store.import_model(gen_file)
    store.import_model(gen_file, overwrite=True)
    store.import_model(gen_file, name="cat2")
    assert {"cat", "cat2"} <= set(_entries())


def test_bad_names_and_unknown_models(gen_file):
    for bad in ("default", "../x", "", "a b", "x.gen.json"):
        with pytest.raises(InputError):
            store.import_model(gen_file, name=bad)
    with pytest.raises(ModelNotFoundError, match="store is empty"):
        store.load_model("nothing-here")
    store.import_model(gen_file)
    with pytest.raises(ModelNotFoundError, match="the store has cat"):
        store.load_model("nothing-here")


def test_failed_import_leaves_nothing(tmp_path):
    bad = tmp_path / "bad.gen.json"
    bad.write_text('[{"scale_factor": 1}, [[4, 15]], ["AAAA"')
    with pytest.raises(ModelFormatError):
        store.import_model(bad)
    assert _entries() == []


def test_default_model(monkeypatch, tmp_path):
    monkeypatch.setattr(store, "DEFAULT_DIR", tmp_path / "empty")
    with pytest.raises(NotBuiltError, match="not yet available"):
        store.load_model("default")
    assert "default" not in [i.name for i in store.list_models()]
    model = SketchRNN(SketchRNNConfig(enc_rnn_size=4, dec_rnn_size=8, z_size=2, num_mixture=2))
    model.save(tmp_path / "shipped", float16=True)
    monkeypatch.setattr(store, "DEFAULT_DIR", tmp_path / "shipped")
    assert store.load_model("default").config.conditional
    assert store.list_models()[-1].name == "default"
    assert store.model_info("default").kind == "vae"


def test_pull_from_a_file_url(gen_file):
    base = gen_file.parent.as_uri() + "/"
    seen = []
    info = store.pull("cat", url_base=base, progress=lambda d, t: seen.append(d))
    assert info.name == "cat" and seen and seen[-1] == gen_file.stat().st_size
    assert store.load_model("cat").metadata["url"].endswith("cat.gen.json")
    with pytest.raises(InputError, match="already"):
        store.pull("cat", url_base=base)
    store.pull("cat", url_base=base, store_name="kitty")
    with pytest.raises(ModelNotFoundError, match="no such model"):
        store.pull("dog", url_base=base)
    assert _entries() == ["cat", "kitty"]  # no temp files left behind


def test_pull_offline_and_bad_downloads(monkeypatch, tmp_path):
    def offline(url, timeout=None):
        raise urllib.error.URLError("[Errno -3] Temporary failure in name resolution")

    real = store.urllib.request.urlopen
    monkeypatch.setattr(store.urllib.request, "urlopen", offline)
    with pytest.raises(VinciError, match="offline") as err:
        store.pull("sheep")
    assert err.value.exit_code == 1 and "quickdraw-models/sketchRNN/large_models/sheep" in str(
        err.value
    )
    # not monkeypatch.undo(): that also drops the isolated VINCI_HOME (conftest)
    monkeypatch.setattr(store.urllib.request, "urlopen", real)
    (tmp_path / "trunc.gen.json").write_text('[{"scale_factor": 2.0}, [[4, 15]]')
    with pytest.raises(ModelFormatError, match="truncated"):
        store.pull("trunc", url_base=tmp_path.as_uri())
    assert _entries() == []


def test_export_round_trip(gen_file, tmp_path):
    store.import_model(gen_file)
    out = store.export("cat", tmp_path / "out.gen.json")
    assert json.loads(out.read_text())[0]["name"] == "cat"
    a = sketch_nll([store.load_model("cat"), store.load_model(out)], [SKETCH])
    assert a[0, 0] == pytest.approx(a[1, 0], rel=1e-6)
    with pytest.raises(InputError, match=r"\.gen\.json"):
        store.export("cat", tmp_path / "out.txt")


# ----------------------------------------------------------------- CLI


def test_cli_models_commands(runner, gen_file, tmp_path, monkeypatch):
    monkeypatch.setattr(store, "DEFAULT_DIR", tmp_path / "no-default")
    r = runner.invoke(app, ["models", "list"])
    assert r.exit_code == 0 and "no models" in r.stdout
    r = runner.invoke(app, ["models", "import", str(gen_file), "--name", "kitty"])
    assert r.exit_code == 0, r.stderr
    assert "imported kitty" in r.stdout
    r = runner.invoke(app, ["models", "list", "--json"])
    listed = json.loads(r.stdout)
    assert [m["name"] for m in listed if m["name"] != "default"] == ["kitty"]
    assert listed[0]["dec_rnn_size"] == 8
    r = runner.invoke(app, ["models", "list"])
    assert r.exit_code == 0 and "kitty" in r.stdout
    r = runner.invoke(app, ["models", "show", "kitty", "--json"])
    assert json.loads(r.stdout)["config"]["scale_factor"] == 7.0
    r = runner.invoke(app, ["models", "show", "kitty"])
    assert "scale_factor" in r.stdout
    r = runner.invoke(app, ["models", "show", str(gen_file), "--json"])
    shown = json.loads(r.stdout)
    assert shown["name"] == "cat" and shown["size_bytes"] == gen_file.stat().st_size
    out = tmp_path / "k.gen.json"
    r = runner.invoke(app, ["models", "export", "kitty", "-o", str(out)])
    assert r.exit_code == 0 and out.is_file()
    r = runner.invoke(app, ["models", "pull", "cat", "--url-base", gen_file.parent.as_uri()])
    assert r.exit_code == 0, r.stderr
    assert "pulled cat" in r.stdout


def test_cli_models_errors(runner, tmp_path):
    bad = tmp_path / "bad.gen.json"
    bad.write_text("[1, 2")
    r = runner.invoke(app, ["models", "import", str(bad)])
    assert r.exit_code == 2 and "bad.gen.json" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    r = runner.invoke(app, ["models", "show", "nope"])
    assert r.exit_code == 2 and "nope" in r.stderr
    r = runner.invoke(app, ["models", "export", "nope", "-o", str(tmp_path / "x.gen.json")])
    assert r.exit_code == 2
    r = runner.invoke(app, ["models", "pull", "cat", "--url-base", tmp_path.as_uri()])
    assert r.exit_code == 2 and "no such model" in r.stderr
    conditional = SketchRNN(
        SketchRNNConfig(enc_rnn_size=4, dec_rnn_size=8, z_size=2, num_mixture=2)
    )
    conditional.save(tmp_path / "vae")
    r = runner.invoke(
        app, ["models", "export", str(tmp_path / "vae"), "-o", str(tmp_path / "v.gen.json")]
    )
    assert r.exit_code == 2 and "conditional" in r.stderr
    assert not (tmp_path / "v.gen.json").exists()
