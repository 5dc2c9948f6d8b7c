"""The downward camera: a view of the field mosaic per pose, camera-fixed shadows, noise and wheels."""

from __future__ import annotations

import cv2
import numpy as np

from replay.simulate.config import GSD_MM, IMAGE_H, IMAGE_W
from replay.simulate.field import Field
from replay.simulate.soil import value_noise

CX = (IMAGE_W - 1) / 2.0
CY = (IMAGE_H - 1) / 2.0
TREAD_PHASES = 12
TREAD_PITCH_M = 0.05
PROJECTION = (
    "pixel-centre coordinates; for a field point (along a, across c) and camera pose (A, C, yaw): "
    "dx = (c - C) / gsd_m, dy = -(a - A) / gsd_m, image_x = cx + cos(yaw)*dx - sin(yaw)*dy, "
    "image_y = cy + sin(yaw)*dx + cos(yaw)*dy; yaw > 0 is a counter-clockwise turn of the robot seen "
    "from above; driving forward (A grows) moves plants down the image (+y)"
)


def project(along: np.ndarray, across: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Image (x, y) of field points seen from camera pose (A, C, yaw): the scene.json convention."""
    a_cam, c_cam, yaw = pose
    g = GSD_MM / 1000.0
    dx = (np.asarray(across) - c_cam) / g
    dy = -(np.asarray(along) - a_cam) / g
    cs, sn = np.cos(yaw), np.sin(yaw)
    return np.stack([CX + cs * dx - sn * dy, CY + sn * dx + cs * dy], -1)


def _wheel_templates(rng: np.random.Generator) -> tuple[list[np.ndarray], np.ndarray]:
    """Wheels in the two bottom corners: BGR images per tread phase, and the covered pixels."""
    h, w = IMAGE_H, IMAGE_W
    cover = np.zeros((h, w), np.uint8)
    rim_specs = []
    for side in (0, 1):
        cx = 28 if side == 0 else w - 28
        centre, axes = (cx, h + 40), (92, 350)
        cv2.ellipse(cover, centre, axes, 0, 0, 360, 1, -1, lineType=cv2.LINE_8)
        rim_specs.append((centre, axes, side))
    grain = value_noise(rng, (h, w), 2.0)
    yy = np.arange(h, dtype=np.float32)[:, None]
    out = []
    for phase in range(TREAD_PHASES):
        img = np.zeros((h, w, 3), np.float32)
        rubber = 32.0 + 6.0 * grain
        lug = ((yy / (TREAD_PITCH_M * 1000 / GSD_MM) + phase / TREAD_PHASES) % 1.0) < 0.45
        rubber = rubber + np.where(lug, 14.0, 0.0)
        img[:] = rubber[..., None]
        for centre, _axes, side in rim_specs:
            inner = 1 if side == 0 else -1
            rc = (centre[0] + inner * 22, centre[1] - 10)
            cv2.ellipse(img, rc, (52, 250), 0, 0, 360, (222, 226, 228), -1, lineType=cv2.LINE_AA)
            cv2.ellipse(img, rc, (52, 250), 0, 0, 360, (150, 152, 156), 3, lineType=cv2.LINE_AA)
            cv2.ellipse(img, (rc[0], rc[1] - 40), (20, 70), 0, 0, 360, (170, 172, 176), -1, lineType=cv2.LINE_AA)
            for k in range(5):  # bolts
                cv2.circle(
                    img,
                    (rc[0] + int(10 * np.cos(k * 1.26)), rc[1] - 40 + int(35 * np.sin(k * 1.26))),
                    3,
                    (90, 92, 95),
                    -1,
                    lineType=cv2.LINE_AA,
                )
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out, cover.astype(bool)


def _shade_map(rng: np.random.Generator, light: str) -> np.ndarray:
    """Camera-fixed multiplicative light: the robot's shadow bands in sun, vignetting always."""
    h, w = IMAGE_H, IMAGE_W
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - CX) / w) ** 2 + ((yy - CY) / h) ** 2
    shade = 1.0 - 0.25 * r2
    if light == "sunny":
        # the robot frame's shadow: a band down the right side and one across the bottom, soft edges
        right = 1.0 / (1.0 + np.exp(-(xx - (w - 120 + rng.uniform(-20, 20))) / 9.0))
        bottom = 1.0 / (1.0 + np.exp(-(yy - (h - 200 + rng.uniform(-30, 30))) / 12.0))
        band = np.maximum(right, bottom * 0.9)
        strut = np.exp(-(((yy - (h * rng.uniform(0.25, 0.4))) / 18.0) ** 2)) * (xx > w * 0.55)
        shadow = np.clip(band + 0.7 * strut, 0.0, 1.0)
        shade *= 1.0 - 0.45 * shadow
        shade *= 1.08
    else:
        shade *= 0.97
    tint = np.array([1.0, 1.0, 1.0], np.float32) if light == "sunny" else np.array([1.04, 1.0, 0.96], np.float32)
    return (shade[..., None] * tint[None, None, :]).astype(np.float32)


class Camera:
    """Renders frame k from the field mosaic: colour (BGR uint8) and the plant label image."""

    def __init__(self, field: Field, light: str, rng: np.random.Generator) -> None:
        self.field = field
        # light as a uint8 multiplier (x/128), sensor noise split into its positive and negative parts,
        # so a frame is three saturating uint8 operations
        self.shade = np.clip(np.round(_shade_map(rng, light) * 128.0), 0, 255).astype(np.uint8)
        wheels, mask = _wheel_templates(rng)
        rows = np.flatnonzero(mask.any(1))
        self.wheel_rows = slice(int(rows[0]), IMAGE_H)  # wheels only touch the bottom rows
        self.wheels = [w[self.wheel_rows] for w in wheels]
        self.wheel_mask = mask[self.wheel_rows]
        noise = np.round(rng.standard_normal((IMAGE_H + 64, IMAGE_W + 64, 3)) * 2.5)
        self.noise_up = np.clip(noise, 0, 255).astype(np.uint8)
        self.noise_down = np.clip(-noise, 0, 255).astype(np.uint8)
        self.seed = int(rng.integers(0, 2**63))

    def affine(self, along: float, across: float, yaw: float) -> np.ndarray:
        """2x3 matrix mapping mosaic pixels to image pixels for this camera pose."""
        qx, qy = self.field.to_px(along, across)
        cs, sn = np.cos(yaw), np.sin(yaw)
        r = np.array([[cs, -sn], [sn, cs]])
        t = np.array([CX, CY]) - r @ np.array([float(qx), float(qy)])
        return np.hstack([r, t[:, None]])

    def render(self, k: int, along: float, across: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``k`` (its lighting noise depends on k alone) from camera pose (along, across, yaw)."""
        rng = np.random.Generator(np.random.PCG64([self.seed, k]))
        m = self.affine(along, across, yaw)
        size = (IMAGE_W, IMAGE_H)
        img = cv2.warpAffine(self.field.colour, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        labels = cv2.warpAffine(self.field.labels, m, size, flags=cv2.INTER_NEAREST, borderValue=0)
        gain = float(1.0 + rng.normal(0.0, 0.02))
        ox, oy = (int(v) for v in rng.integers(0, 64, 2))
        out = cv2.multiply(img, self.shade, scale=gain / 128.0)
        cv2.add(out, self.noise_up[oy : oy + IMAGE_H, ox : ox + IMAGE_W], dst=out)
        cv2.subtract(out, self.noise_down[oy : oy + IMAGE_H, ox : ox + IMAGE_W], dst=out)
        phase = int(np.floor(along / TREAD_PITCH_M * TREAD_PHASES)) % TREAD_PHASES
        np.copyto(out[self.wheel_rows], self.wheels[phase], where=self.wheel_mask[..., None])
        labels[self.wheel_rows][self.wheel_mask] = 0
        return out, labels
