"""What a simulated drive is made of: the config a user chooses and the fixed camera and bed geometry."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from tracking.errors import ConfigError

GENERATOR_VERSION = "vegetrack-sim 1.0"

STAGES = ("seedling", "rosette", "heading")
MOTIONS = ("forward", "back-forth")
FORMATS = ("mcap", "ros2bag", "ros1bag", "folder")
LIGHTS = ("sunny", "cloudy")
# field: look-alike plants, fragments, dark furrows with debris, weeds in the ground truth, neighbouring
# beds, hard light and exposure changes; clean: the drives of generator 1.0, byte for byte
REALISMS = ("field", "clean")

# Camera: the LettuceMOTS set-up (810 x 1080 px portrait, 15 FPS, ~1.4 mm/px from ~1.4 m).
IMAGE_W = 810
IMAGE_H = 1080
FPS = 15
GSD_MM = 1.4
CAMERA_HEIGHT_M = 1.4
CAMERA_OFFSET_ALONG_M = 0.30  # camera ahead of the base (odometry) origin
JPEG_QUALITY = 90

IMAGE_TOPIC = "/camera/down/image_raw/compressed"
ODOM_TOPIC = "/odom"
SPRAY_TOPIC = "/sprayer/events"
ODOM_PER_FRAME = 2  # odometry at 30 Hz


@dataclass(frozen=True)
class SimConfig:
    """One simulated field pass. Same config, same bytes."""

    stage: str = "rosette"
    motion: str = "forward"
    frames: int = 120
    seed: int = 0
    format: str = "mcap"
    weeds: float = 0.0  # weeds per plant, roughly (0 = none)
    light: str = "sunny"
    sprayer_faults: float = 0.0  # fraction of nozzle passes that go wrong (half missed, half sprayed twice)
    nozzle_offset_m: float = 0.50  # nozzle line behind the image centre, on the ground
    speed_mps: float = 0.375
    drop_rate: float = 0.01  # chance that a camera frame is lost
    realism: str = "field"  # "field" (realistic, see REALISMS) or "clean" (generator 1.0's drives)

    def __post_init__(self) -> None:
        for name, allowed in (
            ("stage", STAGES),
            ("motion", MOTIONS),
            ("format", FORMATS),
            ("light", LIGHTS),
            ("realism", REALISMS),
        ):
            value = getattr(self, name)
            if value not in allowed:
                raise ConfigError(f"--{name} must be one of {', '.join(allowed)}, got {value!r}")
        if not 1 <= self.frames <= 100_000:
            raise ConfigError(f"--frames must be between 1 and 100000, got {self.frames}")
        if self.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {self.seed}")
        if not 0.0 <= self.weeds <= 10.0:
            raise ConfigError(f"--weeds must be between 0 and 10, got {self.weeds}")
        if not 0.0 <= self.sprayer_faults <= 1.0:
            raise ConfigError(f"--sprayer-faults must be between 0 and 1, got {self.sprayer_faults}")
        if not 0.0 <= self.nozzle_offset_m <= 0.7:
            raise ConfigError(
                f"nozzle_offset_m must be between 0 and 0.7 (inside the view), got {self.nozzle_offset_m}"
            )
        if not 0.05 <= self.speed_mps <= 2.0:
            raise ConfigError(f"speed_mps must be between 0.05 and 2.0, got {self.speed_mps}")
        if not 0.0 <= self.drop_rate <= 0.2:
            raise ConfigError(f"drop_rate must be between 0 and 0.2, got {self.drop_rate}")


@dataclass(frozen=True)
class SimResult:
    """What :func:`replay.simulate.simulate` wrote."""

    outdir: Path
    drive: Path  # drive.mcap | drive/ | drive.bag | images/
    gt: Path
    plants: Path
    scene: Path
    frames: int
    dropped_frames: int
    plant_count: int
    spray_events: int
    render_s: float  # mosaic + per-frame rendering and JPEG encoding (not the drive or GT writing)
    total_s: float
    paths: tuple[Path, ...] = field(default=())
    mosaic_s: float = 0.0  # the field rendered once (soil, plants, weeds)
    frame_ms: dict[str, float] = field(default_factory=dict)  # per-frame medians: render, jpeg, write, gt
