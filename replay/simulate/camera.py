"""The downward camera: a view of the field mosaic per pose, camera-fixed shadows, noise and wheels."""

from __future__ import annotations

import cv2
import numpy as np

from replay.simulate.config import GSD_MM, IMAGE_H, IMAGE_W
from replay.simulate.field import Field
from replay.simulate.fieldlight import apply_light, make_field_light, wind_for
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


WHEEL_BAND = 340  # the wheels cover only the bottom rows


def _wheel_templates(rng: np.random.Generator) -> tuple[list[np.ndarray], np.ndarray]:
    """Wheels in the two bottom corners, seen from above and a little from the side: a black lugged
    tyre with the white rim showing on its inner side. For the bottom ``WHEEL_BAND`` rows: BGR images
    per tread phase, and the covered pixels.
    """
    h, w, y0 = WHEEL_BAND, IMAGE_W, IMAGE_H - WHEEL_BAND
    cover = np.zeros((h, w), np.uint8)
    static = np.zeros((h, w, 3), np.float32)  # flank and rim, the same in every phase
    alpha = np.zeros((h, w), np.float32)
    grain = value_noise(rng, (h, w), 1.5)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for sgn, x_tyre in ((1, 20), (-1, w - 20)):
        cv2.ellipse(cover, (x_tyre, IMAGE_H + 40 - y0), (112, 360), 0, 0, 360, 1, -1)
        rc, ra = (x_tyre + sgn * 40, IMAGE_H + 60 - y0), (56, 280)
        flank = np.zeros((h, w), np.float32)
        cv2.ellipse(flank, (rc[0] - sgn * 6, rc[1]), (ra[0] + 14, ra[1] + 30), 0, 0, 360, 1.0, -1, cv2.LINE_AA)
        static += flank[..., None] * (48.0 - static)
        rim = np.zeros((h, w), np.float32)
        cv2.ellipse(rim, rc, ra, 0, 0, 360, 1.0, -1, lineType=cv2.LINE_AA)
        lit = np.clip(1.0 - 0.35 * np.abs(xx - rc[0]) / ra[0], 0.0, 1.0) * (212.0 + 4.0 * grain)
        static += rim[..., None] * (lit[..., None] * np.asarray([0.98, 1.0, 1.02], np.float32) - static)
        cv2.ellipse(static, rc, ra, 0, 0, 360, (140, 142, 146), 4, lineType=cv2.LINE_AA)
        hub = (rc[0] + sgn * 8, rc[1] - 90)
        cv2.ellipse(static, hub, (18, 60), 0, 0, 360, (160, 162, 166), -1, cv2.LINE_AA)
        for k in range(6):  # wheel nuts
            a = k * np.pi / 3
            cv2.circle(static, (hub[0] + int(11 * np.cos(a)), hub[1] + int(38 * np.sin(a))), 3, (70, 72, 75), -1, 16)
        np.maximum(alpha, flank, out=alpha)
    pitch = TREAD_PITCH_M * 1000 / GSD_MM
    chevron = yy + y0 + 0.35 * np.abs(xx - w / 2)
    out = []
    for phase in range(TREAD_PHASES):
        lug = ((chevron / pitch + phase / TREAD_PHASES) % 1.0) < 0.5  # lugs shift as the wheel turns
        rubber = (26.0 + 5.0 * grain + np.where(lug, 16.0, 0.0))[..., None]
        img = rubber + alpha[..., None] * (static - rubber)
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
        right = 1.0 / (1.0 + np.exp(-(xx - (w - 165 + rng.uniform(-20, 20))) / 9.0))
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

    def __init__(self, field: Field, light: str, rng: np.random.Generator, realism: str = "clean") -> None:
        self.field = field
        # light as a uint8 multiplier (x/128), sensor noise split into its positive and negative parts,
        # so a frame is three saturating uint8 operations
        self.shade = np.clip(np.round(_shade_map(rng, light) * 128.0), 0, 255).astype(np.uint8)
        self.wheels, self.wheel_mask = _wheel_templates(rng)
        self.wheel_rows = slice(IMAGE_H - WHEEL_BAND, IMAGE_H)
        noise = np.round(rng.standard_normal((IMAGE_H + 64, IMAGE_W + 64, 3)) * 2.5)
        self.noise_up = np.clip(noise, 0, 255).astype(np.uint8)
        self.noise_down = np.clip(-noise, 0, 255).astype(np.uint8)
        self.seed = int(rng.integers(0, 2**63))
        self.extra = None
        if realism == "field":
            reach = float(np.median([p.reach_mm for p in field.plants])) / GSD_MM if field.plants else 50.0
            self.extra = make_field_light(rng, light, *wind_for(reach))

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
        if self.extra is None:
            img = cv2.warpAffine(self.field.colour, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            labels = cv2.warpAffine(self.field.labels, m, size, flags=cv2.INTER_NEAREST, borderValue=0)
        else:  # the field profile: the leaves move a little from frame to frame
            mx, my = self.extra.maps(k, cv2.invertAffineTransform(m))
            img = cv2.remap(self.field.colour, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            labels = cv2.remap(self.field.labels, mx, my, cv2.INTER_NEAREST, borderValue=0)
        gain = float(1.0 + rng.normal(0.0, 0.02))
        ox, oy = (int(v) for v in rng.integers(0, 64, 2))
        out = cv2.multiply(img, self.shade, scale=gain / 128.0)
        if self.extra is not None:
            out = apply_light(self.extra, out, k, rng)
        cv2.add(out, self.noise_up[oy : oy + IMAGE_H, ox : ox + IMAGE_W], dst=out)
        cv2.subtract(out, self.noise_down[oy : oy + IMAGE_H, ox : ox + IMAGE_W], dst=out)
        phase = int(np.floor(along / TREAD_PITCH_M * TREAD_PHASES)) % TREAD_PHASES
        np.copyto(out[self.wheel_rows], self.wheels[phase], where=self.wheel_mask[..., None])
        labels[self.wheel_rows][self.wheel_mask] = 0
        return out, labels
