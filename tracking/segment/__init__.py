"""Segmenters: an image goes in, :class:`~tracking.instances.Instances` come out."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np

from tracking.errors import ConfigError, ModelError
from tracking.instances import Instances
from tracking.overlay import override

C = TypeVar("C")


class Segmenter(Protocol):
    """Anything that turns a BGR uint8 image (H, W, 3) into instances."""

    name: str

    def __call__(self, image: np.ndarray) -> Instances: ...


def make_segmenter(spec: str = "exg", config: Any = None, where: str = "config") -> Segmenter:
    """The segmenter named by ``spec``: ``"exg"`` (the built-in classical one) or a path to a ``.onnx`` model.

    ``config`` is the matching config dataclass (:class:`~tracking.segment.exg.ExgConfig` or
    :class:`~tracking.segment.onnx_yolo.OnnxConfig`), a mapping of overrides onto its defaults (as
    read from a TOML table), or None for the defaults. ``where`` names the mapping's source (a TOML file)
    in errors.
    """
    spec = str(spec)
    if spec.lower() == "exg":
        from tracking.segment.exg import ExgConfig, ExgSegmenter

        return ExgSegmenter(_config(ExgConfig, config, "exg", where))
    if spec.lower().endswith(".onnx"):
        from tracking.segment.onnx_yolo import OnnxConfig, OnnxSegmenter

        return OnnxSegmenter(Path(spec), _config(OnnxConfig, config, "onnx", where))
    raise ModelError(f"unknown segmenter {spec!r}: use 'exg' or a path to a .onnx model")


def _config(cls: type[C], config: C | Mapping[str, Any] | None, kind: str, where: str) -> C:
    if config is None:
        return cls()
    if isinstance(config, cls):
        return config
    if isinstance(config, Mapping):
        return override(cls(), config, where, f"segmenter.{kind}")
    raise ConfigError(f"{where}: segmenter.{kind}: expected a {cls.__name__} or a mapping, got {type(config).__name__}")
