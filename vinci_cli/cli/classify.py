"""`vinci classify`: what does each sketch show? The recogniser (and the bank)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from vinci_cli.cli.common import DeviceChoice, console

READERS = (".json", ".ndjson", ".svg")


def _read(path: Path) -> list[Any]:
    """The sketch records of one file, by its suffix."""
    from vinci_cli.errors import DataFormatError
    from vinci_cli.sketch.formats import read_ndjson, read_sketches, read_svg

    suffix = path.suffix.lower()
    if not path.is_file():
        raise DataFormatError(f"{path}: no such file" if not path.exists()
                              else f"{path}: not a file")
    if suffix == ".ndjson":
        return read_ndjson(path)
    if suffix == ".svg":
        return [read_svg(path)]
    if suffix == ".json":
        return read_sketches(path)
    raise DataFormatError(f"{path}: unknown sketch format {suffix or '(no suffix)'!r}; use a "
                          f"{', '.join(READERS)} file")


def _row(doc: dict[str, Any]) -> str:
    top = ", ".join(f"{c} {p:.2f}" for c, p in doc["top"])
    mark = "yes" if doc["recognized"] else "no"
    line = (f"{doc['file']} #{doc['index']}: {doc['class']} (p {doc['p']:.2f}, "
            f"recognized: {mark}); top: {top}")
    if "bank" in doc:
        b = doc["bank"]
        line += (f"; bank: {b['class']} (p {b['p']:.2f}, margin {b['margin']:.2f}, "
                 f"recognized: {'yes' if b['recognized'] else 'no'})")
    return line


def register(app: typer.Typer) -> None:
    @app.command("classify")
    def classify(
        files: Annotated[list[Path], typer.Argument(
            help="Sketch files: sketch JSON, .ndjson (Quick, Draw!) or .svg.")],
        as_json: Annotated[bool, typer.Option(
            "--json", help="One JSON object per sketch, per line.")] = False,
        top: Annotated[int, typer.Option(
            help="How many of the most probable outputs to list.")] = 3,
        recogniser: Annotated[Path | None, typer.Option(
            help="A recogniser folder (model.safetensors + config.json). "
                 "[default: the embedded one]")] = None,
        bank: Annotated[str | None, typer.Option(
            help="Also classify with the likelihood bank of this folder of Sketch-RNN "
                 "models (or NAME,NAME,...); its verdict is under 'bank'.")] = None,
        device: Annotated[DeviceChoice, typer.Option(
            help="Where torch runs.")] = DeviceChoice.auto,
    ) -> None:
        """Classify sketches: the recogniser's class (or 'none'), its calibrated p, and
        whether it is recognised (not 'none' and p >= the recogniser's threshold).

        With --json each line is {"file", "index", "class", "p", "recognized",
        "top": [[class, p], ...]} (plus "bank": {"class", "p", "margin", "recognized"}).
        """
        from vinci_cli.creativity.recogniser import load_recogniser
        from vinci_cli.device import resolve_device
        from vinci_cli.errors import InputError

        if top < 1:
            raise InputError(f"--top must be at least 1, got {top}")
        rec = load_recogniser(recogniser, resolve_device(device.value))
        records = [(str(f), i, r.strokes) for f in files for i, r in enumerate(_read(f))]
        strokes = [s for *_, s in records]
        verdicts = rec.classify(strokes, top=top)
        banked: list[Any] = []
        if bank is not None:
            from vinci_cli.creativity.bank import ClassBank

            banked = ClassBank.load(bank).classify(strokes)
        for j, ((name, i, _), v) in enumerate(zip(records, verdicts, strict=True)):
            doc: dict[str, Any] = {"file": name, "index": i, **v.to_json()}
            if banked:
                b = banked[j]
                doc["bank"] = {"class": b.label, "p": float(b.probs[b.index]),
                               "margin": float(b.margin), "recognized": bool(b.recognised)}
            if as_json:
                typer.echo(json.dumps(doc))
            else:
                console.print(_row(doc), markup=False, soft_wrap=True)
