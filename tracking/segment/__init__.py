"""Segmenters: an image goes in, :class:`~tracking.instances.Instances` come out."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from tracking.instances import Instances


class Segmenter(Protocol):
    """Anything that turns a BGR uint8 image (H, W, 3) into instances."""

    name: str

    def __call__(self, image: np.ndarray) -> Instances: ...
