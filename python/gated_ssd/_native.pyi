"""Type stubs of the compiled extension ``gated_ssd._native`` (use the ``gated_ssd`` package)."""

from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class GatedSsdError(Exception):
    """Base class of every error gated_ssd raises for its own reasons."""

class WeightsError(GatedSsdError):
    """A weights file is missing, unreadable, or not a model this engine runs."""

    file: Optional[str]

class ImageError(GatedSsdError):
    """One frame could not be processed."""

    index: Optional[int]
    path: Optional[str]

class DeviceError(GatedSsdError):
    """No usable GPU adapter, or the GPU failed (device lost, out of memory)."""

    device_lost: bool

# width, height, gate_logits, gate_prob, dispatched, and the native-endian bytes of boxes
# f32 [N, 4], scores f32 [N], class ids i64 [N]; names; early_gate_prob
FrameTuple = Tuple[
    int,
    int,
    Optional[Tuple[float, float]],
    Optional[float],
    bool,
    bytearray,
    bytearray,
    bytearray,
    List[str],
    Optional[float],
]
# A path, or a C-contiguous HxWx3 uint8 array (any object with the buffer protocol).
NativeFrame = Union[str, npt.NDArray[np.uint8]]

def build_checkout() -> str: ...

class Detector:
    def __init__(
        self,
        weights: str,
        gate_threshold: Optional[float] = None,
        f16: bool = False,
        adapter: Optional[str] = None,
        gate_mode: str = "gated",
        score_threshold: Optional[float] = None,
        iou: float = 0.45,
        max_detections: int = 200,
        max_batch: int = 6,
        early_gate: bool = True,
        early_gate_threshold: Optional[float] = None,
    ) -> None: ...
    def detect(self, frames: Sequence[NativeFrame]) -> List[Union[FrameTuple, ImageError]]: ...
    def raw(
        self, frames: Sequence[NativeFrame], force_dispatch: Optional[Sequence[bool]] = None
    ) -> Tuple[
        List[Union[FrameTuple, ImageError]],
        int,
        int,
        bytearray,
        bytearray,
        bytearray,
        bytearray,
    ]:
        """(frames, anchors, classes, gate_logits f32 [N, 2], frame_index i64 [K],
        loc f32 [K, anchors, 4], conf f32 [K, anchors, classes]) as native-endian bytes."""
    @property
    def weights(self) -> str: ...
    @property
    def classes(self) -> List[str]: ...
    gate_threshold: float
    @property
    def early_gate_threshold(self) -> Optional[float]: ...
    score_threshold: float
    gate_mode: str
    @property
    def max_batch(self) -> int: ...
    @property
    def adapter(self) -> str: ...
    @property
    def f16(self) -> bool: ...
    @property
    def metadata(self) -> Dict[str, str]: ...
    @property
    def notes(self) -> List[str]: ...
