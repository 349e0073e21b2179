"""gated_ssd: a gated EfficientNet SSD300 pedestrian detector on the GPU (wgpu/WGSL), for Python.

A frame gate after the backbone decides per frame whether a person may be in view; frames it
judges empty skip the SSD extras, the heads and post-processing. The engine is the Rust crate
``gated-ssd``; this package runs it on numpy arrays, PIL images or image files::

    import gated_ssd
    det = gated_ssd.Detector()                       # the shipped person weights
    for f in det.detect(["cam0.jpg", "cam1.jpg"]):   # one result per frame, in order
        print(f.gate_prob, f.dispatched, f.boxes, f.scores, f.names)

Creating a Detector builds the GPU pipelines (seconds on a software adapter); reuse it.
The GIL is released while the GPU works, so other Python threads keep running.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._native import DeviceError, GatedSsdError, ImageError, WeightsError

__all__ = [
    "Detector",
    "Frame",
    "RawOutputs",
    "GatedSsdError",
    "WeightsError",
    "ImageError",
    "DeviceError",
    "WEIGHTS_ENV",
    "find_weights",
]
__version__ = _native.__version__

#: Environment variable naming the weights file used when ``weights`` is not given.
WEIGHTS_ENV = "GATED_SSD_WEIGHTS"

_SHIPPED = "person.safetensors"

FrameLike = Union[np.ndarray, str, os.PathLike, "PIL.Image.Image"]  # noqa: F821


def _candidates() -> List[Tuple[str, Path]]:
    """Where the shipped weights may be, in the order they are tried (after ``GATED_SSD_WEIGHTS``)."""
    here = Path(__file__).resolve().parent
    places = [("package data", here / "data" / _SHIPPED)]
    # An editable install (maturin develop) or a run from the checkout: python/gated_ssd/ -> repo.
    places.append(("checkout", here.parent.parent / "weights" / _SHIPPED))
    built = Path(_native.build_checkout()).resolve() / "weights" / _SHIPPED
    if built != places[-1][1]:
        places.append(("checkout the extension was built from", built))
    return places


def find_weights(weights: Union[str, os.PathLike, None] = None) -> Path:
    """The weights file a Detector uses: ``weights`` when given, else ``$GATED_SSD_WEIGHTS``,
    else the shipped ``person.safetensors`` in the package's data, else in the checkout.

    Raises WeightsError naming every place tried when none exists.
    """
    if weights is not None:
        p = Path(weights)
        if not p.is_file():
            raise _weights_error(str(p), f"weights {p}: no such file")
        return p
    env = os.environ.get(WEIGHTS_ENV)
    if env:
        p = Path(env)
        if p.is_file():
            return p
        raise _weights_error(str(p), f"weights {p} (from ${WEIGHTS_ENV}): no such file")
    tried = []
    for what, p in _candidates():
        if p.is_file():
            return p
        tried.append(f"{p} ({what})")
    msg = f"no weights file found; tried ${WEIGHTS_ENV} (not set), " + ", ".join(tried)
    raise _weights_error(None, msg)


def _weights_error(file: Optional[str], msg: str) -> WeightsError:
    e = WeightsError(msg)
    e.file = file
    return e


@dataclass
class Frame:
    """The result for one frame, as the Rust ``Frame``.

    ``boxes`` are ``x1, y1, x2, y2`` in the frame's pixels (``float32``, ``N x 4``), best score
    first; ``labels`` are class indices into ``Detector.classes`` (0 is background and never
    reported), ``names`` the class names. A frame that could not be processed (a file that
    does not decode, an empty array) has ``error`` set to its ImageError, no gate values and
    no detections; the other frames of the call are unaffected.
    """

    width: int
    height: int
    gate_logits: Optional[Tuple[float, float]]
    gate_prob: Optional[float]
    dispatched: bool
    boxes: np.ndarray
    scores: np.ndarray
    labels: np.ndarray
    names: List[str]
    #: The early gate's probability, with weights that have one (``None`` otherwise). A
    #: frame it stopped has ``gate_prob`` ``None``: the gate never ran on it.
    early_gate_prob: Optional[float] = None
    error: Optional[ImageError] = None

    @property
    def ok(self) -> bool:
        """Whether the frame was processed."""
        return self.error is None

    def __len__(self) -> int:
        return len(self.scores)


def _frame(item) -> Frame:
    """A Frame from the extension's tuple (arrays as bytes) or ImageError instance."""
    if isinstance(item, BaseException):
        empty = np.zeros((0,), np.float32)
        return Frame(
            0, 0, None, None, False, np.zeros((0, 4), np.float32), empty, np.zeros((0,), np.int64), [], error=item
        )
    width, height, logits, prob, dispatched, boxes, scores, ids, names, early = item
    return Frame(
        width,
        height,
        logits,
        prob,
        dispatched,
        np.frombuffer(boxes, np.float32).reshape(-1, 4),
        np.frombuffer(scores, np.float32),
        np.frombuffer(ids, np.int64),
        names,
        early,
    )


@dataclass
class RawOutputs:
    """Gate logits and raw head outputs (torchvision's order, before softmax and decoding),
    as the CLI's ``--raw`` file.

    ``gate_logits``: ``float32 [N, 2]`` (background, person; NaN rows for frames that failed
    or with ``gate_mode="off"``). ``frame_index``: ``int64 [K]``, the dispatched frames.
    ``loc``: ``float32 [K, anchors, 4]`` (``bbox_regression``); ``conf``: ``float32
    [K, anchors, classes]`` (``cls_logits``). ``frames``: the per-frame results, as ``detect``.
    """

    gate_logits: np.ndarray
    frame_index: np.ndarray
    loc: np.ndarray
    conf: np.ndarray
    frames: List[Frame] = field(default_factory=list)


def _is_pil(x) -> bool:
    return type(x).__module__.startswith("PIL.") and hasattr(x, "convert")


def _array(i: int, a: np.ndarray) -> np.ndarray:
    """Check an array frame; strided views become C-contiguous (the only copy made)."""
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"frames[{i}]: expected an HxWx3 array (RGB), got shape {a.shape}")
    if a.dtype != np.uint8:
        raise ValueError(f"frames[{i}]: expected dtype uint8, got {a.dtype} (scale to 0..255 and use .astype(numpy.uint8))")
    return a if a.flags.c_contiguous else np.ascontiguousarray(a)


def _prepare(frames) -> list:
    """Paths to ``str``, PIL images to ``HxWx3`` uint8 arrays, arrays checked (the engine reads
    them in place)."""
    if isinstance(frames, np.ndarray):
        if frames.ndim == 4:
            return [_array(i, a) for i, a in enumerate(frames)]
        raise ValueError(f"frames: expected a list of HxWx3 arrays or an NxHxWx3 array, got an array of shape {frames.shape}")
    if isinstance(frames, (str, os.PathLike)) or _is_pil(frames):
        raise TypeError("frames: expected a list of frames; wrap a single frame in a list")
    out = []
    for i, f in enumerate(frames):
        if isinstance(f, os.PathLike):
            f = os.fspath(f)
            if isinstance(f, bytes):
                f = os.fsdecode(f)
        elif _is_pil(f):
            f = np.asarray(f.convert("RGB"))
        elif isinstance(f, np.ndarray):
            f = _array(i, f)
        elif not isinstance(f, str):
            raise TypeError(f"frames[{i}]: expected an HxWx3 uint8 numpy array, a path or a PIL image, got {type(f).__name__}")
        out.append(f)
    return out


class Detector:
    """A loaded model with its static GPU plan.

    Args:
        weights: a safetensors weights file; ``None`` finds the shipped person weights (see
            :func:`find_weights`).
        gate_threshold: person probability a frame must exceed to go through the heads;
            ``None`` takes the weights' recommended value (0.5 when the file has none).
        f16: store feature maps as f16 where the adapter has ``shader-f16`` (arithmetic
            stays f32). ``False`` leaves it to ``GATED_SSD_F16``, as the CLI without ``--f16``.
        adapter: a case-insensitive substring of the GPU adapter's name; ``None`` picks the
            best (``GATED_SSD_ADAPTER`` / ``GATED_SSD_BACKEND`` apply).
        gate_mode: ``"gated"`` (the gate decides), ``"ungated"`` (every frame through the
            heads, the gate still reported) or ``"off"`` (no gate at all).
        score_threshold: minimum class score of a reported detection; ``None`` takes the
            weights' recommended score (torchvision's 0.01 when the file has none), as the CLI.
        iou: NMS IoU threshold. max_detections: detections kept per frame.
        max_batch: frames per GPU batch (clamped to the device's limits); longer inputs are split.
        early_gate: use the weights' early gate where the file has one (frames it stops skip
            features.6..8 and the gate too); ``False`` runs the paper's gate alone.
        early_gate_threshold: the early gate's threshold; ``None`` takes the weights' value.

    Raises:
        WeightsError: the file is missing, unreadable or not a model this engine runs.
        DeviceError: no usable GPU adapter.
        ValueError: an option out of range.
    """

    def __init__(
        self,
        weights: Union[str, os.PathLike, None] = None,
        gate_threshold: Optional[float] = None,
        f16: bool = False,
        adapter: Optional[str] = None,
        *,
        gate_mode: str = "gated",
        score_threshold: Optional[float] = None,
        iou: float = 0.45,
        max_detections: int = 200,
        max_batch: int = 6,
        early_gate: bool = True,
        early_gate_threshold: Optional[float] = None,
    ) -> None:
        path = find_weights(weights)
        self._native = _native.Detector(
            str(path),
            gate_threshold,
            bool(f16),
            adapter,
            gate_mode,
            score_threshold,
            iou,
            max_detections,
            max_batch,
            bool(early_gate),
            early_gate_threshold,
        )

    def detect(self, frames: Sequence[FrameLike]) -> List[Frame]:
        """Detect in every frame: one :class:`Frame` per input, in order.

        ``frames``: a list of ``HxWx3`` ``uint8`` RGB numpy arrays (C-contiguous ones are read
        in place, not copied: do not modify them from another thread during the call; strided
        views are copied), image file paths, or
        PIL images; or one ``NxHxWx3`` array. A wrong shape or dtype raises ``ValueError``
        naming ``frames[i]`` before any GPU work. A file that does not decode costs only its
        own result (``Frame.error``). A GPU failure raises DeviceError.
        """
        return [_frame(x) for x in self._native.detect(_prepare(frames))]

    def raw(self, frames: Sequence[FrameLike], force_dispatch: Optional[Sequence[bool]] = None) -> RawOutputs:
        """Like :meth:`detect`, also returning the gate logits and raw head outputs.

        ``force_dispatch``: one flag per frame; with ``gate_mode="gated"`` exactly the flagged
        frames go through the heads, whatever the gate decides (the gate still runs and is
        reported). ``[True] * len(frames)`` gives every frame's head outputs.
        """
        flags = None if force_dispatch is None else [bool(b) for b in force_dispatch]
        per_frame, anchors, classes, gate, index, loc, conf = self._native.raw(_prepare(frames), flags)
        return RawOutputs(
            np.frombuffer(gate, np.float32).reshape(-1, 2),
            np.frombuffer(index, np.int64),
            np.frombuffer(loc, np.float32).reshape(-1, anchors, 4),
            np.frombuffer(conf, np.float32).reshape(-1, anchors, classes),
            [_frame(x) for x in per_frame],
        )

    @property
    def weights(self) -> str:
        """Path of the weights file in use."""
        return self._native.weights

    @property
    def classes(self) -> List[str]:
        """Class names, background first (``labels`` index into this)."""
        return self._native.classes

    @property
    def gate_threshold(self) -> float:
        """The gate threshold in use (settable, in [0, 1])."""
        return self._native.gate_threshold

    @gate_threshold.setter
    def gate_threshold(self, value: float) -> None:
        self._native.gate_threshold = value

    @property
    def early_gate_threshold(self) -> Optional[float]:
        """The early gate's threshold, ``None`` when the plan has none."""
        return self._native.early_gate_threshold

    @property
    def score_threshold(self) -> float:
        """Minimum score of a reported detection (settable, in [0, 1])."""
        return self._native.score_threshold

    @score_threshold.setter
    def score_threshold(self, value: float) -> None:
        self._native.score_threshold = value

    @property
    def gate_mode(self) -> str:
        """``"gated"``, ``"ungated"`` or ``"off"`` (settable)."""
        return self._native.gate_mode

    @gate_mode.setter
    def gate_mode(self, value: str) -> None:
        self._native.gate_mode = value

    @property
    def max_batch(self) -> int:
        """Frames per GPU batch after clamping to the device's limits."""
        return self._native.max_batch

    @property
    def adapter(self) -> str:
        """The GPU adapter in use, in words."""
        return self._native.adapter

    @property
    def f16(self) -> bool:
        """Whether feature maps are stored as f16."""
        return self._native.f16

    @property
    def metadata(self) -> dict:
        """The weights file's metadata (arch, classes, recommended thresholds, ...)."""
        return dict(self._native.metadata)

    def __repr__(self) -> str:
        return f"Detector(weights={self.weights!r}, gate_threshold={self.gate_threshold}, adapter={self.adapter!r})"
