"""A procedural texture with natural-image statistics for the simulated scene (``pattern =
"scene"``): nothing is read from outside the package.

Natural images have an amplitude spectrum falling about as ``1/f`` and are made of occluding
objects with edges; the texture is ``1/f`` noise (random phases) with random shapes drawn over it
(ellipses, polygons, lines: log-uniform sizes, random grey levels), then a little fine ``1/f``
grain on top, like a weathered concrete or a printed panel. It is not periodic, so no part of it
matches another (the scene sensor refuses a repeated texture).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

#: The simulated scene's plane in its part frame (m): x0, y0, x1, y1 of the textured rectangle
#: (z = 0), around the point the cells' cameras look at (the boards' centres).
SCENE_EXTENT_M = (-0.30, -0.25, 0.50, 0.35)
#: Texel of the simulated scene (m): about 0.8 px at 0.4 m with the cells' 1100 px focal length.
SCENE_TEXEL_M = 0.0003


@dataclass(frozen=True)
class PlaneTexture:
    """A texture on the plane ``z = 0`` of a part frame: ``image`` in [0, 1] (1 white), the
    coordinates (m) of its pixel (0, 0) *edge* ``(x0, y0)`` and the texel size (m)."""

    image: NDArray[np.float32]
    x0: float
    y0: float
    texel: float


def pink_noise(
    shape: tuple[int, int], rng: np.random.Generator, exponent: float = 1.0
) -> NDArray[np.float32]:
    """Gaussian noise with an amplitude spectrum ``1/f**exponent``, zero mean, unit std."""
    h, w = shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    spec = (rng.normal(size=f.shape) + 1j * rng.normal(size=f.shape)) / f**exponent
    spec[0, 0] = 0.0
    img = np.fft.irfft2(spec, s=(h, w))
    img = (img - img.mean()) / max(float(img.std()), 1e-12)
    return np.asarray(img, dtype=np.float32)


def _shapes(img: NDArray[np.float32], rng: np.random.Generator, n: int) -> None:
    """Draw ``n`` random shapes over ``img`` in place (sizes log-uniform over two decades), each
    blended over what is below it (drawn in its own bounding box only)."""
    h, w = img.shape
    side = min(h, w)
    for _ in range(n):
        size = float(np.exp(rng.uniform(np.log(side / 150.0), np.log(side / 6.0))))
        cx, cy = float(rng.uniform(0, w)), float(rng.uniform(0, h))
        grey = float(rng.uniform(0.05, 0.95))
        kind = int(rng.integers(0, 3))
        alpha = float(rng.uniform(0.5, 1.0))
        r = int(size) + 2
        bx0, by0 = max(0, int(cx) - r), max(0, int(cy) - r)
        bx1, by1 = min(w, int(cx) + r + 1), min(h, int(cy) + r + 1)
        if bx1 <= bx0 or by1 <= by0:
            continue
        roi = img[by0:by1, bx0:bx1]
        layer = roi.copy()
        ox, oy = cx - bx0, cy - by0
        if kind == 0:
            axes = (max(1, int(size)), max(1, int(size * rng.uniform(0.3, 1.0))))
            angle = float(rng.uniform(0, 180))
            cv2.ellipse(layer, (int(ox), int(oy)), axes, angle, 0, 360, grey, -1, cv2.LINE_AA)
        elif kind == 1:
            k = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0, 2 * np.pi, k))
            rad = size * rng.uniform(0.4, 1.0, k)
            pts = np.stack([ox + rad * np.cos(ang), oy + rad * np.sin(ang)], axis=1)
            cv2.fillPoly(layer, [pts.astype(np.int32)], grey, cv2.LINE_AA)
        else:
            a = float(rng.uniform(0, np.pi))
            d = size * np.array([np.cos(a), np.sin(a)])
            p0 = (int(ox - d[0]), int(oy - d[1]))
            p1 = (int(ox + d[0]), int(oy + d[1]))
            cv2.line(layer, p0, p1, grey, max(1, int(size / 12)), cv2.LINE_AA)
        roi *= np.float32(1.0 - alpha)
        roi += np.float32(alpha) * layer


def natural_texture(shape: tuple[int, int], seed: int = 0, shapes: int = 0) -> NDArray[np.float32]:
    """A ``(h, w)`` texture in [0, 1] with natural-image statistics (see the module); ``shapes``
    random shapes (0: one per 4000 texels, as many as fit a few hundred)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    base = 0.5 + 0.16 * pink_noise(shape, rng)
    img = np.clip(base, 0.0, 1.0).astype(np.float32)
    _shapes(img, rng, shapes or max(50, h * w // 4000))
    img += 0.04 * pink_noise(shape, rng, 0.5)
    return np.asarray(np.clip(img, 0.0, 1.0), dtype=np.float32)


@lru_cache(maxsize=2)
def scene_texture(seed: int = 0) -> PlaneTexture:
    """The simulated scene: :func:`natural_texture` over :data:`SCENE_EXTENT_M`."""
    x0, y0, x1, y1 = SCENE_EXTENT_M
    w = int(round((x1 - x0) / SCENE_TEXEL_M))
    h = int(round((y1 - y0) / SCENE_TEXEL_M))
    img = natural_texture((h, w), seed)
    img.setflags(write=False)
    return PlaneTexture(img, x0, y0, SCENE_TEXEL_M)
