"""The raster recogniser: "what did this person draw?", with a "none of these" answer.

A small CNN reads a 64×64 raster of the sketch (:mod:`vinci_cli.sketch.thumbnail`) and gives
``len(classes) + none_outputs`` logits: the classes, then the outputs whose probabilities
sum to ``"none"`` (one, or one for scribbles and partial drawings and one per negative class
it was trained on, :class:`~vinci_cli.creativity.recogniser_train.TrainConfig`). The logits
are divided by one temperature ``T`` fitted on a validation split (Guo et al. 2017) before
the softmax, so the probabilities are calibrated; a sketch is *recognised* when its most
probable output is a class (not ``"none"``) and that probability is at least ``threshold``.
Both numbers are chosen by the training (:mod:`vinci_cli.creativity.recogniser_train`,
docs/recogniser.md).

The network is the CNN (:class:`RecogniserNet`), the stroke-sequence net
(:class:`~vinci_cli.creativity.sequence_net.SequenceNet`), or an :class:`Ensemble` of
several trained on the same outputs, whose logits are the sum of its members'
log-probabilities (a product of experts, Hinton 2002) before the one temperature.

On disk a recogniser is a folder: ``model.safetensors`` (the weights, float16, or int8 with
one float32 scale per row) and ``config.json`` (format name and version, classes, network
shape, temperature, threshold, the negative classes held out of training, and how the
weights were made). A CNN alone is written as format version 1, as before the other
networks existed; the others need version 2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from safetensors import SafetensorError
from safetensors.torch import load_file, save
from torch import nn

from vinci_cli import fileio, limits
from vinci_cli.creativity.sequence_net import (
    SequenceConfig,
    SequenceNet,
    check_layers,
    config_from_json,
    input_sequences,
)
from vinci_cli.errors import InputError, ModelFormatError, ModelNotFoundError
from vinci_cli.sketch.strokes import as_stroke3, stroke3_to_polylines
from vinci_cli.sketch.thumbnail import STYLES, RasterSpec, rasterise_channels

FORMAT_NAME = "vinci-recogniser"
FORMAT_VERSION = 2
"""The newest format this Vinci writes and reads (it reads 1 as well)."""
CNN_FORMAT_VERSION = 1
"""What a CNN alone is written as, so readers from before the other networks load it."""
NONE = "none"
"""The label of the extra output: the sketch is none of the classes."""
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
ASSET_DIR = Path(__file__).resolve().parent / "assets" / "recogniser"
"""Where the embedded recogniser lives (``vinci classify`` uses it by default)."""
BATCH = 256
"""Sketches per forward pass of :meth:`Recogniser.logits`."""
WEIGHT_FORMATS = ("fp16", "int8", "fp32")
"""How :meth:`Recogniser.save` can store the weights."""
INT8_SCALE = ".int8_scale"
"""Suffix of the per-row scale stored beside an int8 weight."""


@dataclass(frozen=True)
class NetConfig:
    """The shape of the CNN and of its input raster."""

    size: int = 64
    """Side of the square input raster (pixels)."""
    margin: float = 3.0
    """Blank pixels between the sketch's bounding box and the raster's edge."""
    line_width: float = 2.0
    """Line width of the raster (pixels)."""
    channels: tuple[int, int, int, int] = (24, 48, 96, 128)
    """Output channels of the four convolutions (each with BatchNorm and ReLU; the first two
    stride 2, the last two followed by a 2×2 max-pool)."""
    hidden: int = 128
    """Units of the fully connected layer before the logits."""
    dropout: float = 0.2
    """Dropout before the last layer while training (0: none)."""
    style: str = "none"
    """The input style (:class:`~vinci_cli.sketch.thumbnail.RasterSpec`): ``"quickdraw"``
    puts every sketch, in training and in use, in Quick, Draw!'s simplified style before
    rasterising; configs written before this field read as ``"none"``."""
    order_channel: bool = False
    """A second input channel with the strokes' order (the first stroke's ink 1, the
    last's 0.25, :func:`~vinci_cli.sketch.thumbnail.rasterise_polylines`): people and the
    teachers both draw the large shape first and details after; configs written before
    this field read as one channel."""

    def __post_init__(self) -> None:
        if self.size < 16 or self.size % 16:
            raise InputError(f"size must be a multiple of 16 (>= 16), got {self.size}")
        check_layers(self.channels, 4, self.hidden, self.dropout)
        if self.style not in STYLES:
            raise InputError(f"style must be one of {', '.join(STYLES)}, got {self.style!r}")

    @property
    def in_channels(self) -> int:
        return 2 if self.order_channel else 1

    @property
    def raster(self) -> RasterSpec:
        return RasterSpec(size=self.size, margin=self.margin, line_width=self.line_width,
                          style=self.style)

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> NetConfig:
        return config_from_json(cls, obj, "network")


class RecogniserNet(nn.Module):
    """Four convolutions (BatchNorm, ReLU), a hidden layer and ``n_out`` logits."""

    def __init__(self, config: NetConfig, n_out: int) -> None:
        super().__init__()
        c1, c2, c3, c4 = config.channels
        self.config = config
        self.features = nn.Sequential(
            nn.Conv2d(config.in_channels, c1, 5, stride=2, padding=2), nn.BatchNorm2d(c1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.BatchNorm2d(c2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, padding=1), nn.BatchNorm2d(c3), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(c3, c4, 3, padding=1), nn.BatchNorm2d(c4), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(),
        )
        side = config.size // 16
        self.hidden = nn.Linear(c4 * side * side, config.hidden)
        self.out = nn.Linear(config.hidden, n_out)

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Logits of ``x`` ``(B, 1, size, size)``; dropout only in training mode and only
        with a ``generator`` (no global random state is used)."""
        h = torch.relu(self.hidden(self.features(x)))
        p = self.config.dropout
        if self.training and p > 0 and generator is not None:
            keep = torch.rand(h.shape, generator=generator, device=h.device) >= p
            h = h * keep / (1 - p)
        return self.out(h)


def input_raster(polylines: Sequence[ArrayLike], config: NetConfig) -> NDArray[np.float32]:
    """The network's ``(in_channels, size, size)`` input for absolute polylines."""
    return rasterise_channels(polylines, config.raster,
                              (False, True) if config.order_channel else (False,))


def input_rasters(sketches: Sequence[ArrayLike], config: NetConfig) -> NDArray[np.float32]:
    """``(n, in_channels, size, size)`` inputs of stroke-3 sketches."""
    out = np.zeros((len(sketches), config.in_channels, config.size, config.size), np.float32)
    for i, s in enumerate(sketches):
        s3 = as_stroke3(s)
        out[i] = input_raster(stroke3_to_polylines(s3) if len(s3) else [], config)
    return out


def init_weights(net: nn.Module, generator: torch.Generator) -> None:
    """Torch's default initialisation (weights and biases uniform in ``±1/√fan_in``; an
    LSTM's in ``±1/√hidden``), drawn from ``generator`` instead of the global random state
    (BatchNorm keeps 1 and 0)."""
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.Conv2d | nn.Conv1d | nn.Linear):
                bound, tensors = 1.0 / math.sqrt(m.weight[0].numel()), [m.weight, m.bias]
            elif isinstance(m, nn.LSTM):
                bound, tensors = 1.0 / math.sqrt(m.hidden_size), list(m.parameters())
            else:
                continue
            for t in tensors:
                if t is not None:
                    t.copy_((torch.rand(t.shape, generator=generator) * 2 - 1) * bound)


class Ensemble(nn.Module):
    """Several networks with the same outputs; :func:`net_logits` sums their
    log-probabilities."""

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if len(members) < 2:
            raise InputError(f"an ensemble needs at least 2 networks, got {len(members)}")
        outs = {n_outputs(m) for m in members}
        if len(outs) != 1:
            raise InputError(f"the ensemble's networks have different outputs {sorted(outs)}")
        if any(isinstance(m, Ensemble) for m in members):
            raise InputError("an ensemble's members must be single networks")
        self.members = nn.ModuleList(members)


Net = RecogniserNet | SequenceNet | Ensemble
"""Any network a :class:`Recogniser` holds."""


def n_outputs(net: nn.Module) -> int:
    """The number of logits of ``net``."""
    if isinstance(net, Ensemble):
        return n_outputs(net.members[0])
    return int(net.out.out_features)


def net_inputs(net: RecogniserNet | SequenceNet, sketches: Sequence[ArrayLike]
               ) -> NDArray[np.float32]:
    """The batch ``net`` reads for stroke-3 ``sketches`` (rasters or collated rows)."""
    if isinstance(net, SequenceNet):
        return input_sequences(sketches, net.config)
    return input_rasters(sketches, net.config)


@torch.no_grad()
def net_logits(net: nn.Module, sketches: Sequence[ArrayLike],
               device: torch.device) -> NDArray[np.float32]:
    """``(n, outputs)`` logits of ``sketches`` in batches of :data:`BATCH`; an ensemble's
    are the sum of its members' log-softmaxes (their normalised product of experts)."""
    if isinstance(net, Ensemble):
        parts = [torch.from_numpy(net_logits(m, sketches, device)).log_softmax(dim=1)
                 for m in net.members]
        return torch.stack(parts).sum(dim=0).numpy()
    out = np.zeros((len(sketches), n_outputs(net)), dtype=np.float32)
    net.eval()
    for a in range(0, len(sketches), BATCH):
        x = torch.from_numpy(net_inputs(net, sketches[a:a + BATCH])).to(device)
        out[a:a + BATCH] = net(x).float().cpu().numpy()
    return out


def network_json(net: nn.Module) -> dict[str, Any]:
    """The ``network`` field of ``config.json``: a CNN's shape as before (no ``kind``), a
    sequence net's with ``kind`` ``"sequence"``, an ensemble's members in order."""
    if isinstance(net, Ensemble):
        return {"kind": "ensemble", "members": [network_json(m) for m in net.members]}
    if isinstance(net, SequenceNet):
        return {"kind": "sequence", **net.config.to_json()}
    cfg = asdict(net.config)
    cfg["channels"] = list(cfg["channels"])
    return cfg


def network_from_json(obj: Any, n_out: int, depth: int = 0) -> nn.Module:
    """The (untrained) network that :func:`network_json` wrote; ``ValueError`` or
    :class:`InputError` on a malformed field."""
    if not isinstance(obj, dict):
        raise ValueError("network must be an object")
    kind = obj.get("kind", "cnn")
    rest = {k: v for k, v in obj.items() if k != "kind"}
    if kind == "cnn":
        return RecogniserNet(NetConfig.from_json(rest), n_out)
    if kind == "sequence":
        return SequenceNet(SequenceConfig.from_json(rest), n_out)
    if kind == "ensemble" and depth == 0:
        members = rest.get("members")
        if set(rest) != {"members"} or not isinstance(members, list):
            raise ValueError("an ensemble network holds only a list of members")
        return Ensemble([network_from_json(m, n_out, 1) for m in members])
    raise ValueError(f"network kind {kind!r} is not one of cnn, sequence, ensemble"
                     f"{'' if depth == 0 else ' (within an ensemble: cnn, sequence)'}")


def pack_weights(state: dict[str, torch.Tensor], weights: str) -> dict[str, torch.Tensor]:
    """``state`` as stored: float16; fp32 as is; or int8, where each floating tensor of two
    or more dimensions becomes int8 codes and one float32 scale per row (symmetric, the row's
    largest magnitude at ±127, :data:`INT8_SCALE`), the rest float16."""
    if weights not in WEIGHT_FORMATS:
        raise InputError(f"weights must be one of {', '.join(WEIGHT_FORMATS)}, got {weights!r}")
    out: dict[str, torch.Tensor] = {}
    for k, v in state.items():
        v = v.detach().cpu().contiguous()
        if not v.is_floating_point() or weights == "fp32":
            out[k] = v
        elif weights == "int8" and v.dim() >= 2:
            rows = v.float().reshape(len(v), -1)
            scale = rows.abs().amax(dim=1).clamp(min=1e-12) / 127.0
            out[k] = torch.round(rows / scale[:, None]).to(torch.int8).reshape(v.shape)
            out[k + INT8_SCALE] = scale.contiguous()
        else:
            out[k] = v.half()
    return out


def unpack_weights(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The floating weights that :func:`pack_weights` stored (int8 rows times their scale);
    ``ValueError`` where a scale does not fit its codes."""
    out = {}
    for k, v in state.items():
        if k.endswith(INT8_SCALE):
            continue
        scale = state.get(k + INT8_SCALE)
        if scale is None:
            out[k] = v
            continue
        if v.dtype != torch.int8 or v.dim() < 2 or tuple(scale.shape) != (len(v),):
            raise ValueError(f"{k}: an int8 weight needs int8 codes and one scale a row")
        out[k] = (v.float().reshape(len(v), -1) * scale.float()[:, None]).reshape(v.shape)
    extra = sorted(k for k in state if k.endswith(INT8_SCALE)
                   and k[:-len(INT8_SCALE)] not in state)
    if extra:
        raise ValueError(f"scales without weights {extra[:3]}")
    return out


@dataclass(frozen=True)
class Verdict:
    """The recogniser's answer for one sketch (``label`` is written as ``"class"``)."""

    label: str
    """The most probable output: a class name or ``"none"``."""
    p: float
    """Its calibrated probability."""
    recognized: bool
    """``label`` is not ``"none"`` and ``p >= threshold``."""
    top: list[tuple[str, float]] = field(default_factory=list)
    """The ``top`` most probable outputs (``"none"`` included), most probable first."""

    def to_json(self) -> dict[str, Any]:
        return {"class": self.label, "p": self.p, "recognized": self.recognized,
                "top": [[c, p] for c, p in self.top]}


def log_softmax_t(logits: NDArray[np.floating] | torch.Tensor, temperature: float,
                  n_classes: int | None = None) -> NDArray:
    """Row-wise log-softmax of ``logits / temperature`` (float64 numpy); with
    ``n_classes``, the outputs after the first ``n_classes`` are merged into one last column
    ("none", the log of their summed probability, by log-sum-exp so nothing underflows),
    giving ``n_classes + 1`` columns."""
    z = np.asarray(logits, dtype=np.float64) / temperature
    z = z - z.max(axis=-1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(axis=-1, keepdims=True))
    if n_classes is None or logp.shape[-1] <= n_classes + 1:
        return logp
    rest = logp[..., n_classes:]
    top = rest.max(axis=-1, keepdims=True)
    none = top + np.log(np.exp(rest - top).sum(axis=-1, keepdims=True))
    return np.concatenate([logp[..., :n_classes], none], axis=-1)


def softmax_t(logits: NDArray[np.floating] | torch.Tensor, temperature: float,
              n_classes: int | None = None) -> NDArray:
    """The probabilities of :func:`log_softmax_t` (each row sums to 1)."""
    return np.exp(log_softmax_t(logits, temperature, n_classes))


class Recogniser:
    """A trained (or fresh) network with its classes, temperature and threshold."""

    def __init__(
        self,
        net: Net,
        classes: Sequence[str],
        temperature: float = 1.0,
        threshold: float = 0.5,
        metadata: dict[str, Any] | None = None,
        device: str | torch.device = "cpu",
        none_outputs: int = 1,
    ) -> None:
        classes = tuple(str(c) for c in classes)
        if not classes or len(set(classes)) != len(classes) or NONE in classes:
            raise InputError(f"recogniser classes must be unique names other than {NONE!r}")
        if none_outputs < 1:
            raise InputError(f"none_outputs must be at least 1, got {none_outputs}")
        if n_outputs(net) != len(classes) + none_outputs:
            raise InputError(f"the network has {n_outputs(net)} outputs, not "
                             f"{len(classes) + none_outputs} ({len(classes)} classes + "
                             f"{none_outputs} for {NONE!r})")
        if not (math.isfinite(temperature) and temperature > 0):
            raise InputError(f"temperature must be a positive number, got {temperature}")
        if not 0.0 <= threshold <= 1.0:
            raise InputError(f"threshold must be in [0, 1], got {threshold}")
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.classes = classes
        self.labels = (*classes, NONE)
        self.temperature = float(temperature)
        self.threshold = float(threshold)
        self.none_outputs = int(none_outputs)  # the last outputs, summed into "none"
        self.metadata = dict(metadata or {})

    @property
    def config(self) -> NetConfig:
        """The CNN's shape (the first CNN of an ensemble); :class:`InputError` when there is
        no CNN."""
        nets = self.net.members if isinstance(self.net, Ensemble) else [self.net]
        for n in nets:
            if isinstance(n, RecogniserNet):
                return n.config
        raise InputError("this recogniser has no raster network")

    def rasters(self, sketches: Sequence[ArrayLike]) -> NDArray[np.float32]:
        """``(n, in_channels, size, size)`` inputs of the CNN (:attr:`config`)."""
        return input_rasters(sketches, self.config)

    def logits(self, sketches: Sequence[ArrayLike]) -> NDArray[np.float32]:
        """``(n, len(classes) + none_outputs)`` raw logits (before the temperature)."""
        return net_logits(self.net, sketches, self.device)

    def probabilities(self, sketches: Sequence[ArrayLike]) -> NDArray[np.float64]:
        """``(n, len(classes) + 1)`` calibrated probabilities, the last "none" (each row sums
        to 1)."""
        return softmax_t(self.logits(sketches), self.temperature, len(self.classes))

    def verdicts(self, probs: NDArray[np.floating], top: int = 3) -> list[Verdict]:
        """Verdicts from calibrated probability rows."""
        if top < 1:
            raise InputError(f"--top must be at least 1, got {top}")
        out = []
        for row in np.asarray(probs, dtype=np.float64):
            order = np.argsort(-row, kind="stable")
            best = int(order[0])
            label, p = self.labels[best], float(row[best])
            out.append(Verdict(label, p, label != NONE and p >= self.threshold,
                               [(self.labels[int(j)], float(row[j])) for j in order[:top]]))
        return out

    def classify(self, sketches: Sequence[ArrayLike], top: int = 3) -> list[Verdict]:
        """One :class:`Verdict` per sketch (batched, no gradients)."""
        if top < 1:
            raise InputError(f"--top must be at least 1, got {top}")
        if not len(sketches):
            return []
        return self.verdicts(self.probabilities(sketches), top)

    # ------------------------------------------------------------------ files

    def config_json(self) -> dict[str, Any]:
        version = CNN_FORMAT_VERSION if isinstance(self.net, RecogniserNet) else FORMAT_VERSION
        return {"format": FORMAT_NAME, "format_version": version,
                "classes": list(self.classes), "none": NONE, "none_outputs": self.none_outputs,
                "network": network_json(self.net), "temperature": self.temperature,
                "threshold": self.threshold, **self.metadata}

    def save(self, folder: str | Path, weights: str = "fp16") -> Path:
        """Write ``model.safetensors`` (weights stored as :func:`pack_weights` says) and
        ``config.json``."""
        out = Path(folder)
        state = pack_weights(self.net.state_dict(), weights)
        out.mkdir(parents=True, exist_ok=True)
        fileio.write_bytes(out / WEIGHTS_FILE, save(state))
        fileio.write_json(out / CONFIG_FILE, self.config_json())
        return out

    @classmethod
    def load(cls, folder: str | Path, device: str | torch.device = "cpu") -> Recogniser:
        """Read a recogniser folder; a missing one raises :class:`ModelNotFoundError`, a
        malformed one :class:`ModelFormatError`, each naming the file."""
        d = Path(folder)
        cfg_path, w_path = d / CONFIG_FILE, d / WEIGHTS_FILE
        if not d.is_dir():
            raise ModelNotFoundError(f"{d}: no such recogniser folder")
        for p in (cfg_path, w_path):
            if not p.is_file():
                raise ModelNotFoundError(f"{p}: missing (a recogniser folder holds "
                                         f"{CONFIG_FILE} and {WEIGHTS_FILE})")
        try:
            doc = limits.load_json(limits.read_bytes(cfg_path, str(cfg_path), ModelFormatError),
                                   str(cfg_path), ModelFormatError)
        except ModelFormatError:
            raise
        except (ValueError, OSError) as exc:  # JSONDecodeError, UnicodeDecodeError
            raise ModelFormatError(f"{cfg_path}: not a readable JSON file ({exc})") from None
        try:
            if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
                raise ValueError(f"not a {FORMAT_NAME} config (format field)")
            version = doc.get("format_version")
            if version not in (CNN_FORMAT_VERSION, FORMAT_VERSION) or isinstance(version, bool):
                raise ValueError(f"format_version {version!r} is not supported (this Vinci "
                                 f"reads {CNN_FORMAT_VERSION} and {FORMAT_VERSION})")
            classes = [str(c) for c in doc["classes"]]
            network = doc.get("network", {})
            if version == CNN_FORMAT_VERSION and isinstance(network, dict) \
                    and "kind" in network:
                raise ValueError("network kind needs format_version 2")
            temperature, threshold = float(doc["temperature"]), float(doc["threshold"])
            # recognisers written before the field have one "none" output
            none_outputs = doc.get("none_outputs", 1)
            if not isinstance(none_outputs, int) or isinstance(none_outputs, bool) \
                    or not 1 <= none_outputs <= 10_000:
                raise ValueError(f"none_outputs must be an integer in 1..10000, got "
                                 f"{none_outputs!r}")
            net = network_from_json(network, len(classes) + none_outputs)
            rest = {k: v for k, v in doc.items() if k not in (
                "format", "format_version", "classes", "none", "none_outputs", "network",
                "temperature", "threshold")}
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise ModelFormatError(f"{cfg_path}: {exc}") from None
        limits.check("npz_bytes", w_path.stat().st_size, str(w_path), ModelFormatError)
        try:
            state = load_file(str(w_path))
        except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
            raise ModelFormatError(f"{w_path}: not a readable safetensors file ({exc})") from None
        try:
            state = unpack_weights(state)
        except ValueError as exc:
            raise ModelFormatError(f"{w_path}: {exc}") from None
        expected = net.state_dict()
        if set(state) != set(expected):
            missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
            raise ModelFormatError(f"{w_path}: tensors do not match config.json "
                                   f"(missing {missing[:3]}, unexpected {extra[:3]})")
        for k, v in state.items():
            if tuple(v.shape) != tuple(expected[k].shape):
                raise ModelFormatError(f"{w_path}: {k} has shape {tuple(v.shape)}, config.json "
                                       f"needs {tuple(expected[k].shape)}")
            if v.is_floating_point() and not torch.isfinite(v).all():
                raise ModelFormatError(f"{w_path}: {k} holds NaN or infinite values")
        net.load_state_dict({k: v.to(expected[k].dtype) for k, v in state.items()})
        try:
            return cls(net, classes, temperature, threshold, rest, device, none_outputs)
        except InputError as exc:
            raise ModelFormatError(f"{cfg_path}: {exc}") from None


class NoRecogniserError(ModelNotFoundError):
    """The embedded recogniser is absent (a failure of the install, exit 1)."""

    exit_code = 1


def load_recogniser(spec: str | Path | None = None,
                    device: str | torch.device = "cpu") -> Recogniser:
    """The recogniser in folder ``spec``, or the embedded one (``None``); an empty embedded
    folder raises :class:`ModelNotFoundError` saying that none is installed."""
    if spec is None:
        if not (ASSET_DIR / WEIGHTS_FILE).is_file():
            raise NoRecogniserError(
                f"no recogniser is installed (nothing at {ASSET_DIR}); train one with "
                "`vinci recogniser train` and pass --recogniser DIR")
        spec = ASSET_DIR
    return Recogniser.load(spec, device)
