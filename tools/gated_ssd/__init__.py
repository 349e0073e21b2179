"""PyTorch reference of the gated-ssd model (the engine's file format is this model's state_dict)."""
from .model import build, ARCHS  # noqa: F401
