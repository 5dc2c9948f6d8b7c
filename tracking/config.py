"""Tracker configuration: one frozen dataclass tree, presets, and TOML/CLI overlays.

A TOML config file carries the tracker's settings under a ``[tracker]`` table, e.g.::

    [tracker.association]
    t_all = 0.15
    [tracker.features]
    n_fd = 7

CLI flags ``--set tracker.association.t_all=0.15`` (see :func:`parse_sets`) are applied after it.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from tracking.errors import ConfigError
from tracking.fieldmap import FieldConfig
from tracking.fragments import FragmentConfig
from tracking.kalman import KalmanConfig
from tracking.overlay import check_choices
from tracking.segment.colour import ColourConfig
from tracking.segment.lobes import LobeConfig
from tracking.shape import ANGLE_DIVISOR_DEG, EDGE_MARGIN_PX, FD_FLOOR, N_FD


@dataclass(frozen=True)
class FeatureConfig:
    """Shape features (paper, Feature Extraction)."""

    n_fd: int = N_FD  # I: Fourier descriptors kept (FD_1..FD_I)
    edge_margin_px: int = EDGE_MARGIN_PX  # a box this close to the top/bottom edge is incomplete
    angle_divisor_deg: float = ANGLE_DIVISOR_DEG  # θ is used as θ_deg / this, to match R's magnitude
    fd_floor: float = FD_FLOOR  # |Γ1| floored at this × |Γ0| (0 = the paper's formula exactly)
    use_contour: bool = True  # FD part of the shape vector (ablation: contour only / blob only)
    use_blob: bool = True  # R, θ part of the shape vector

    def __post_init__(self) -> None:
        if self.n_fd < 1:
            raise ValueError(f"n_fd must be >= 1, got {self.n_fd}")
        if not (self.use_contour or self.use_blob):
            raise ValueError("use_contour and use_blob cannot both be false")
        if self.angle_divisor_deg <= 0:
            raise ValueError(f"angle_divisor_deg must be > 0, got {self.angle_divisor_deg}")
        if self.fd_floor < 0 or self.edge_margin_px < 0:
            raise ValueError(f"fd_floor and edge_margin_px must be >= 0, got {self.fd_floor}, {self.edge_margin_px}")


Matching = Literal["most", "gain"]
MATCHINGS: tuple[str, ...] = get_args(Matching)
TrackerName = Literal["paper", "field"]


@dataclass(frozen=True)
class AssociationConfig:
    """Data association (paper, Data Association, eq. 12-17)."""

    t_all: float = 0.1  # T_all: gate on the overall cost δ
    t_p: float = 0.4  # T_p: gate on the position cost δp = −GIoU
    alpha_active: float = 1.0  # α for tracks matched in the previous frame
    alpha_inactive: float = 0.0  # α for stored tracks out of view
    id_window: int = 6  # s: stored tracks with IDs in [ID_min − s, ID_max + s] are candidates
    # An incomplete detection (touching the top/bottom edge) continues an active track when
    # δp < incomplete_t_p, by position alone; otherwise it stays untracked (ID 0) until complete.
    incomplete_t_p: float = 0.4
    # How the Hungarian step treats gated pairs: "most" (the paper: gated pairs cost ∞, i.e. a big M)
    # makes the most admissible matches, then the cheapest; "gain" (the field preset) the cheapest total
    # where a match left unmade costs its gate (T_all, or incomplete_t_p), so no good match is traded for
    # an extra poor one (see costs.assign).
    matching: Matching = "most"

    def __post_init__(self) -> None:
        check_choices(self)
        if self.id_window < 0:
            raise ValueError(f"id_window must be >= 0, got {self.id_window}")
        if self.alpha_active < 0 or self.alpha_inactive < 0:
            raise ValueError(f"alphas must be >= 0, got {self.alpha_active}, {self.alpha_inactive}")
        if self.t_p <= -1.0 or self.incomplete_t_p <= -1.0:  # δp = −GIoU >= -1: such a gate admits nothing
            raise ValueError(f"t_p and incomplete_t_p must be > -1, got {self.t_p}, {self.incomplete_t_p}")


def _field_association() -> AssociationConfig:
    # position from the field map and shape for active and returning tracks alike. T_p = 0 (GIoU > 0): the
    # paper's 0.4 admits a neighbour whose box only touches, and alike touching heads then swap tracks
    return AssociationConfig(alpha_inactive=1.0, matching="gain", t_p=0.0)


@dataclass(frozen=True)
class TrackerConfig:
    """Every tracker parameter. ``name`` picks the tracker implementation (see ``make_tracker``).

    The defaults are the ``field`` preset (:data:`DEFAULT_PRESET`); ``preset("paper")`` gives the paper's.
    """

    name: TrackerName = "field"
    features: FeatureConfig = field(default_factory=FeatureConfig)
    association: AssociationConfig = field(default_factory=_field_association)
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    fieldmap: FieldConfig = field(default_factory=FieldConfig)  # used by the field tracker only
    fragments: FragmentConfig = field(default_factory=FragmentConfig)  # field tracker: one plant, one instance
    lobes: LobeConfig = field(default_factory=LobeConfig)  # field tracker: weeds bridged to a plant split off
    colours: ColourConfig = field(default_factory=ColourConfig)  # field tracker: weeds of another colour split off

    def __post_init__(self) -> None:
        check_choices(self)


PRESETS: tuple[str, ...] = get_args(TrackerName)
DEFAULT_PRESET: TrackerName = "field"


def preset(name: str) -> TrackerConfig:
    """The named preset. ``paper``: the LettuceMOTS defaults (I = 5, T_all = 0.1, T_p = 0.4, s = 6);
    ``field``: :class:`TrackerConfig`'s defaults."""
    if name == "paper":
        return TrackerConfig(name="paper", association=AssociationConfig())
    if name == "field":
        return TrackerConfig()
    raise ConfigError(f"unknown tracker preset {name!r} (known: {', '.join(PRESETS)})")


def parse_sets(items: Iterable[str], prefix: str = "tracker.") -> dict[str, Any]:
    """``["tracker.association.t_all=0.15", ...]`` as a nested mapping for ``override``.

    Values are Python/TOML-like literals (numbers, true/false, quoted strings); anything else is a
    string. Keys not under ``prefix`` are ignored (they belong to another component).
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        key = key.strip()
        if not key.startswith(prefix):
            continue
        text = raw.strip()
        lowered = text.lower()
        if lowered in ("true", "false"):
            value: Any = lowered == "true"
        else:
            try:
                value = ast.literal_eval(text)
            except (ValueError, SyntaxError):
                value = text
        node = out
        parts = key[len(prefix) :].split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {p!r} is both a value and a table")
        node[parts[-1]] = value
    return out
