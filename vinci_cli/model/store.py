"""The model store: ``$VINCI_HOME/models/<name>/`` plus the embedded default model.

Each entry is a directory in Vinci's own format (``model.safetensors`` + ``config.json``,
see :meth:`vinci_cli.model.sketch_rnn.SketchRNN.save`). ``$VINCI_HOME`` defaults to the per-user
data directory (``platformdirs.user_data_dir("vinci")``). Entries are written to a hidden
staging directory (``.staging-NAME-XXXXXXXX``) first and renamed into place, so a failed
import leaves nothing behind; one killed mid-write leaves a staging directory that the next
import (under the store's lock, :mod:`vinci_cli.folders`) removes. Each entry carries the
marker ``.vinci-folder.json`` (kind ``model``); ``--force`` replaces only a model.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import platformdirs

from vinci_cli import folders
from vinci_cli.errors import InputError, ModelNotFoundError, NotBuiltError, VinciError
from vinci_cli.model.classes import bind_class, bind_mean_class
from vinci_cli.model.sketch_rnn import CONFIG_FILE, WEIGHTS_FILE, SketchRNN
from vinci_cli.model.sketch_rnn_js import read_gen_json, write_gen_json

HOME_ENV = "VINCI_HOME"
DEFAULT_NAME = "default"
DEFAULT_DIR = Path(__file__).resolve().parent / "assets" / "default"
"""The embedded default model (a small full VAE trained by ``vinci pretrain --data shapes``)."""
PULL_URL = "https://storage.googleapis.com/quickdraw-models/sketchRNN/large_models/"
"""The public bucket of Magenta's sketch-rnn-js models (``<class>.gen.json``)."""
MAX_DOWNLOAD = 64 * 1024 * 1024
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_STAGING = re.compile(r"^\.(staging-|old-|download-)|^\.[A-Za-z0-9][A-Za-z0-9_.-]*\.[a-z0-9_]{8}$")
"""Hidden staging folders and downloads: this version's, and the ``.NAME.XXXXXXXX`` ones
an earlier version's killed import left."""


class ModelInfo(NamedTuple):
    """What ``vinci models list/show`` report about one model."""

    name: str
    path: str
    kind: str
    """``vae`` (encoder + conditional decoder) or ``decoder`` (unconditional)."""
    dec_rnn_size: int
    num_mixture: int
    layer_norm: bool
    scale_factor: float
    max_seq_len: int
    source: str
    size_bytes: int
    classes: tuple[str, ...] = ()
    """The classes of a class-conditional model (empty: a one-class model)."""

    def to_dict(self) -> dict[str, Any]:
        return self._asdict()


def home() -> Path:
    """``$VINCI_HOME`` or the per-user data directory."""
    env = os.environ.get(HOME_ENV)
    if env:
        return Path(env).expanduser()
    return Path(platformdirs.user_data_dir("vinci"))


def models_dir() -> Path:
    return home() / "models"


def check_name(name: str) -> str:
    """A store name: letters, digits, ``_ . -``, up to 64 characters; not ``default``.

    The whole name must match (``re.match`` with ``$`` would let ``"evil\\n"`` through and
    make a folder with a newline in its name); control characters are refused by name."""
    if isinstance(name, str) and any(ord(c) < 32 or 127 <= ord(c) < 160 for c in name):
        raise InputError(f"model name {name!r}: contains a control character")
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name.endswith(".json"):
        raise InputError(
            f"model name {name!r}: use letters, digits, '_', '.', '-' (up to 64, "
            "starting with a letter or digit)"
        )
    if name == DEFAULT_NAME:
        raise InputError(f"model name {name!r} is reserved for the embedded default model")
    return name


def _is_model_dir(path: Path) -> bool:
    return (path / CONFIG_FILE).is_file() and (path / WEIGHTS_FILE).is_file()


def _store_entry(name: str) -> Path | None:
    if not _NAME.match(name):
        return None
    path = models_dir() / name
    return path if _is_model_dir(path) else None


def default_available() -> bool:
    return _is_model_dir(DEFAULT_DIR)


def _load_default(device: Any) -> SketchRNN:
    if not default_available():
        raise NotBuiltError(
            "the embedded default model is not yet available in this build "
            f"({DEFAULT_DIR} holds no model); use --model with a store name or a .gen.json "
            "file (see `vinci models import`)"
        )
    return SketchRNN.load(DEFAULT_DIR, device=device)


def load_model(spec: str | os.PathLike[str], device: Any = "cpu") -> SketchRNN:
    """Load ``spec``: a store name, ``"default"``, a model directory or a ``.gen.json`` file,
    optionally followed by ``:CLASS`` to take one class of a class-conditional model
    (``default:sheep``, :func:`vinci_cli.model.classes.bind_class`).

    A bare name is looked up in the store first; anything else is taken as a path.
    """
    text = os.fspath(spec)
    if text == DEFAULT_NAME:
        return _load_default(device)
    head, sep, wanted = text.rpartition(":")
    if sep and head and wanted and not Path(text).expanduser().exists():
        model = load_model(head, device)
        if not model.config.classes:
            raise InputError(f"model {text!r}: {head} has no classes (drop ':{wanted}')")
        try:
            return bind_class(model, wanted)
        except ValueError as exc:
            raise InputError(f"model {text!r}: {exc}") from None
    entry = _store_entry(text)
    if entry is not None:
        return SketchRNN.load(entry, device=device)
    path = Path(text).expanduser()
    if path.is_dir():
        return SketchRNN.load(path, device=device)
    if path.is_file():
        return read_gen_json(path).to(device)
    names = [m.name for m in list_models() if m.name != DEFAULT_NAME]
    known = f"; the store has {', '.join(names)}" if names else "; the store is empty"
    raise ModelNotFoundError(
        f"model {text!r}: no such store entry, model directory or .gen.json file{known} "
        "(import one with `vinci models import FILE.gen.json` or `vinci models pull NAME`)"
    )


def load_guide(spec: str | os.PathLike[str], model: SketchRNN, device: Any = "cpu") -> SketchRNN:
    """The model given no class that class guidance (``sampling.sample(guide=)``) pushes
    ``spec``'s drawings away from: the mean-class model of ``spec``'s class-conditional
    model (``default`` and ``default:sheep`` alike). ``model`` is ``spec`` already loaded;
    only a one-class spec (``MODEL:CLASS``) loads its class model again. A model without
    classes has none."""
    text = os.fspath(spec)
    if not model.config.classes:
        head, sep, _ = text.rpartition(":")
        if sep and head and not Path(text).expanduser().exists():
            model = load_model(head, device)
        if not model.config.classes:
            raise InputError(f"model {text!r} has no classes: class guidance needs a "
                             "class-conditional model (such as default)")
    return bind_mean_class(model)


def _info(name: str, path: Path, model: SketchRNN | None = None) -> ModelInfo:
    """Describe the model directory (or ``.gen.json`` file) at ``path``."""
    model = model or SketchRNN.load(path)
    cfg = model.config
    files = [path] if path.is_file() else [f for f in path.iterdir() if f.is_file()]
    size = sum(f.stat().st_size for f in files)
    return ModelInfo(
        name=name,
        path=str(path),
        kind="vae" if cfg.conditional else "decoder",
        dec_rnn_size=cfg.dec_rnn_size,
        num_mixture=cfg.num_mixture,
        layer_norm=cfg.layer_norm,
        scale_factor=cfg.scale_factor,
        max_seq_len=cfg.max_seq_len,
        source=str(model.metadata.get("source", "vinci")),
        size_bytes=size,
        classes=tuple(cfg.classes),
    )


def list_models() -> list[ModelInfo]:
    """Every valid store entry (sorted by name), then the embedded default if present."""
    out = []
    root = models_dir()
    if root.is_dir():
        for path in sorted(root.iterdir()):
            if path.name.startswith(".") or not _is_model_dir(path):
                continue
            with contextlib.suppress(VinciError):
                out.append(_info(path.name, path))
    if default_available():
        with contextlib.suppress(VinciError):
            out.append(_info(DEFAULT_NAME, DEFAULT_DIR))
    return out


def model_info(spec: str) -> ModelInfo:
    """Describe one model (a store name, ``default``, or a path)."""
    if spec == DEFAULT_NAME:
        return _info(DEFAULT_NAME, DEFAULT_DIR, _load_default("cpu"))
    entry = _store_entry(spec)
    if entry is not None:
        return _info(spec, entry)
    model = load_model(spec)
    path = Path(spec).expanduser()
    return _info(str(model.metadata.get("name") or path.name), path, model)


def _remove_staging(root: Path) -> None:
    """Remove the staging folders and downloads killed imports left (under the lock)."""
    for path in root.iterdir():
        old = re.match(r"^\.old-(.+)-[a-z0-9_]{8}$", path.name)
        if old and (path / "entry").is_dir() and not (root / old[1]).exists():
            os.replace(path / "entry", root / old[1])  # killed mid --force: put it back
        if _STAGING.match(path.name):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)


@contextlib.contextmanager
def _store_lock() -> Iterator[Path]:
    """Hold the store's lock (one writer at a time) and clean what killed writers left."""
    root = models_dir()
    root.mkdir(parents=True, exist_ok=True)
    with folders.lock(root, option="the model store"):
        _remove_staging(root)
        yield root


def _install(model: SketchRNN, name: str, overwrite: bool) -> ModelInfo:
    """Save ``model`` as store entry ``name`` via a staging dir and a rename (the caller
    holds :func:`_store_lock`)."""
    root = models_dir()
    final = root / name
    if final.exists() and not overwrite:
        raise InputError(f"model {name!r} is already in the store ({final}); pass --force")
    if final.exists() and (not final.is_dir() or folders.kind_of(final) != folders.MODEL):
        raise InputError(f"{final} is in the store's folder but holds no model; it is "
                         f"left as it is (move it away to use the name {name!r})")
    tmp = Path(tempfile.mkdtemp(prefix=f".staging-{name}-", dir=root))
    old: Path | None = None
    try:
        model.save(tmp, metadata={"name": name})
        folders.mark(tmp, folders.MODEL)
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=f".old-{name}-", dir=root))
            os.replace(final, old / "entry")
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and (old / "entry").exists() and not final.exists():
            os.replace(old / "entry", final)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return _info(name, final)


def _default_name(path: Path, model: SketchRNN) -> str:
    stem = path.name
    for suffix in (".gen.json", ".json"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    return stem or str(model.metadata.get("name", "model"))


def import_model(
    path: str | os.PathLike[str], name: str | None = None, overwrite: bool = False
) -> ModelInfo:
    """Import a ``.gen.json`` file (or a Vinci model directory) into the store."""
    p = Path(path).expanduser()
    if p.is_dir():
        model = SketchRNN.load(p)
    elif p.is_file():
        model = read_gen_json(p)
    else:
        raise ModelNotFoundError(f"{p}: no such model file or directory")
    target = check_name(_default_name(p, model) if name is None else name)
    with _store_lock():
        return _install(model, target, overwrite)


Progress = Callable[[int, int | None], None]
"""``progress(bytes_done, bytes_total_or_None)``."""


def pull(
    name: str,
    url_base: str = PULL_URL,
    *,
    store_name: str | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
    timeout: float = 30.0,
) -> ModelInfo:
    """Download ``NAME.gen.json`` from ``url_base`` into a temp file, check it, import it."""
    check_name(name)
    target = check_name(name if store_name is None else store_name)
    if (models_dir() / target).exists() and not overwrite:
        raise InputError(f"model {target!r} is already in the store; pass --force")
    url = url_base.rstrip("/") + "/" + name + ".gen.json"
    with _store_lock():  # the download too: the lock's cleaning never takes a live one
        return _download(url, name, target, overwrite, progress, timeout)


def _download(url: str, name: str, target: str, overwrite: bool, progress: Progress | None,
              timeout: float) -> ModelInfo:
    fd, tmp_name = tempfile.mkstemp(prefix=f".download-{name}.", suffix=".gen.json",
                                    dir=models_dir())
    tmp = Path(tmp_name)
    try:
        try:
            with urllib.request.urlopen(url, timeout=timeout) as resp, os.fdopen(fd, "wb") as out:
                fd = -1
                total = resp.headers.get("Content-Length") if hasattr(resp, "headers") else None
                total_n = int(total) if total and str(total).isdigit() else None
                done = 0
                while chunk := resp.read(1 << 16):
                    done += len(chunk)
                    if done > MAX_DOWNLOAD:
                        raise VinciError(f"{url}: download exceeds {MAX_DOWNLOAD >> 20} MiB")
                    out.write(chunk)
                    if progress is not None:
                        progress(done, total_n)
        except urllib.error.HTTPError as exc:
            if exc.code == 404:
                raise ModelNotFoundError(f"{url}: no such model (HTTP 404)") from None
            raise VinciError(f"{url}: download failed (HTTP {exc.code} {exc.reason})") from None
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, FileNotFoundError):
                raise ModelNotFoundError(f"{url}: no such model file") from None
            raise VinciError(
                f"{url}: cannot download ({exc.reason}); are you offline? "
                "`vinci models import FILE.gen.json` imports a local copy"
            ) from None
        except (TimeoutError, OSError) as exc:
            raise VinciError(f"{url}: cannot download ({exc})") from None
        model = read_gen_json(tmp)
        model.metadata["source"] = "sketch-rnn-js"
        model.metadata["url"] = url
        return _install(model, target, overwrite)
    finally:
        if fd >= 0:
            os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def export(spec: str, path: str | os.PathLike[str]) -> Path:
    """Write model ``spec`` as a sketch-rnn-js ``.gen.json`` (unconditional LSTM decoders)."""
    out = Path(path)
    if not out.name.endswith(".json"):
        raise InputError(f"{out}: the output must be a .gen.json file")
    model = load_model(spec)
    name = str(model.metadata.get("name") or _default_name(out, model))
    return write_gen_json(model, out, name=name)
