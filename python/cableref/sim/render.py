"""Render a calibration pattern as seen by a camera with the full OpenCV model (distortion too).

For every output pixel (supersampled), the undistorted ray is intersected with the board plane
``z = 0`` of the pattern frame (a homography on the undistorted normalised coordinates) and the
board texture is sampled there. The texture has an integer number of texels per square, about one
texel per subsample, so every square edge lies on a texel boundary and bilinear sampling gives a
continuous ramp centred on the true edge; averaging the subsamples (area antialiasing) then leaves
corner positions unbiased. The per-camera ray map is cached, so a frame costs a
``perspectiveTransform``, a ``remap`` and a ``resize``.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import VisionError
from cableref.sim.texture import PlaneTexture
from cableref.vision import apriltag
from cableref.vision.camera_model import Camera
from cableref.vision.pattern import Pattern

_RAY_CACHE: OrderedDict[tuple[Any, ...], tuple[NDArray[np.float32], NDArray[np.float64]]] = (
    OrderedDict()
)
_TEX_CACHE: OrderedDict[tuple[Any, ...], tuple[NDArray[np.float32], float, float]] = OrderedDict()
_CACHE_SIZE = 4


def _rays(camera: Camera, ss: int) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Undistorted normalised coordinates of every subsample, ``(h*ss, w*ss, 2)`` float32, and
    the corners of their bounding box (a linear function is extreme at one of them)."""
    key = (camera.camera_matrix.tobytes(), camera.dist_coeffs.tobytes(), camera.image_size, ss)
    hit = _RAY_CACHE.get(key)
    if hit is not None:
        _RAY_CACHE.move_to_end(key)
        return hit
    w, h = camera.image_size
    off = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(w)[:, None] + off[None, :]).reshape(-1)
    ys = (np.arange(h)[:, None] + off[None, :]).reshape(-1)
    grid = np.empty((ys.size, xs.size, 2), dtype=np.float64)
    grid[:, :, 0] = xs[None, :]
    grid[:, :, 1] = ys[:, None]
    pts = grid.reshape(-1, 1, 2)
    if np.any(camera.dist_coeffs != 0):
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        und = cv2.undistortPoints(
            pts, camera.camera_matrix, camera.dist_coeffs, None, None, None, crit
        )
    else:
        k = camera.camera_matrix
        und = np.empty_like(pts)
        und[..., 1] = (pts[..., 1] - k[1, 2]) / k[1, 1]
        und[..., 0] = (pts[..., 0] - k[0, 2] - k[0, 1] * und[..., 1]) / k[0, 0]
    rays = und.reshape(ys.size, xs.size, 2).astype(np.float32)
    x0, x1 = float(rays[..., 0].min()), float(rays[..., 0].max())
    y0, y1 = float(rays[..., 1].min()), float(rays[..., 1].max())
    box = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    _RAY_CACHE[key] = (rays, box)
    if len(_RAY_CACHE) > _CACHE_SIZE:
        _RAY_CACHE.popitem(last=False)
    return rays, box


def rasterize(
    rects: NDArray[np.float64], shape: tuple[int, int], x0: float, y0: float, texel: float
) -> NDArray[np.float32]:
    """Black rectangles ``[x0, y0, x1, y1]`` (m, not overlapping) on white, as a texture of
    ``shape`` texels in [0, 1] whose pixel (0, 0) edge is at ``(x0, y0)``: each texel holds the
    white fraction of its area, so an edge between texels is where it lies, to the texel's
    fraction (an AprilTag's gap needs no whole number of cells)."""
    h, w = shape
    ink = np.zeros((h, w), dtype=np.float64)
    u = (rects[:, [0, 2]] - x0) / texel
    v = (rects[:, [1, 3]] - y0) / texel
    for (a, b), (c, d) in zip(u, v, strict=True):
        i0, i1 = max(0, int(np.floor(a))), min(w, int(np.ceil(b)))
        j0, j1 = max(0, int(np.floor(c))), min(h, int(np.ceil(d)))
        if i1 <= i0 or j1 <= j0:
            continue
        ii = np.arange(i0, i1, dtype=np.float64)
        jj = np.arange(j0, j1, dtype=np.float64)
        cx = np.clip(np.minimum(ii + 1, b) - np.maximum(ii, a), 0.0, 1.0)
        cy = np.clip(np.minimum(jj + 1, d) - np.maximum(jj, c), 0.0, 1.0)
        ink[j0:j1, i0:i1] += cy[:, None] * cx[None, :]
    return np.asarray(1.0 - np.clip(ink, 0.0, 1.0), dtype=np.float32)


def board_texture(
    pattern: Pattern, texels_per_square: int, margin_squares: float = 1.0
) -> tuple[NDArray[np.float32], float, float]:
    """The board as an image in [0, 1] (1 white), and the board coordinates (m) of the texture's
    pixel (0, 0) *edge* ``(x0, y0)`` (the texel size is ``pattern.texel_unit /
    texels_per_square``: a square's, or an AprilTag cell's). The margin is ``margin_squares``
    times the pattern's quiet zone (one square for a board)."""
    k = int(texels_per_square)
    key = (pattern.canonical_spec, k, margin_squares)
    hit = _TEX_CACHE.get(key)
    if hit is not None:
        _TEX_CACHE.move_to_end(key)
        return hit
    if pattern.kind == "apriltag-grid":
        out = _tag_texture(pattern, k, margin_squares)
        _TEX_CACHE[key] = out
        if len(_TEX_CACHE) > _CACHE_SIZE:
            _TEX_CACHE.popitem(last=False)
        return out
    nx, ny = pattern.squares
    m = int(round(margin_squares * k))
    if pattern.kind == "chessboard":
        q, p = np.mgrid[0:ny, 0:nx]
        squares = ((p + q) % 2 == 1).astype(np.float32)  # square (0, 0) at the corner is black
        board = np.kron(squares, np.ones((k, k), dtype=np.float32))
        tex = np.pad(board, m, constant_values=1.0)
    else:
        img = pattern.charuco_board.generateImage((nx * k + 2 * m, ny * k + 2 * m), marginSize=m)
        tex = img.astype(np.float32) / 255.0
    s = pattern.square
    texel = s / k
    x0 = -s - m * texel
    out = (np.ascontiguousarray(tex), x0, x0)
    _TEX_CACHE[key] = out
    if len(_TEX_CACHE) > _CACHE_SIZE:
        _TEX_CACHE.popitem(last=False)
    return out


def _tag_texture(
    pattern: Pattern, k: int, margin_squares: float
) -> tuple[NDArray[np.float32], float, float]:
    texel = pattern.texel_unit / k
    ex0, ey0, ex1, ey1 = pattern.extent
    m = int(round(margin_squares * pattern.quiet_zone / texel))
    x0, y0 = ex0 - m * texel, ey0 - m * texel
    w = int(round((ex1 - ex0) / texel)) + 2 * m
    h = int(round((ey1 - ey0) / texel)) + 2 * m
    tex = rasterize(apriltag.black_cells(pattern), (h, w), x0, y0, texel)
    return np.ascontiguousarray(tex), x0, y0


def render(
    pattern: Pattern | str,
    camera: Camera,
    T_cw: NDArray[Any],
    *,
    blur_px: float = 0.0,
    noise_std: float = 0.0,
    jpeg_quality: int | None = None,
    rng: np.random.Generator | None = None,
    supersample: int = 2,
    black: float = 25.0,
    white: float = 230.0,
    background: float = 110.0,
    margin_squares: float = 1.0,
    texels_per_square: int | None = None,
    occlusion: float = 0.0,
) -> NDArray[np.uint8]:
    """Grayscale uint8 image ``(h, w)`` of the pattern at pose ``T_cw`` (pattern to camera, m).

    ``blur_px``: Gaussian blur sigma (px) after rendering; ``noise_std``: additive Gaussian noise
    in grey levels; ``jpeg_quality``: encode and decode as JPEG at that quality (None: no JPEG).
    The board is drawn with a white margin of ``margin_squares`` squares on a ``background``
    grey; a board seen from behind is not drawn.

    ``texels_per_square`` fixes the texture resolution; by default it is chosen from the board's
    distance (about one texel per subsample). A sequence of renders of nearby poses (a simulated
    camera) should fix it: a resolution that switches with the distance shifts the rendered edges
    by a fraction of a texel, a pose-dependent bias of about 0.01 deg that a look-and-move loop
    would chase.

    ``occlusion``: the fraction of the board, along its x axis from its ``-x`` edge (margin
    included), covered by a sheet of ``background`` grey lying on the board (it moves with the
    board): a board partly hidden or cut off.
    """
    pat = Pattern.parse(pattern) if isinstance(pattern, str) else pattern
    R, t = _check_pose(T_cw)
    ss = _check_finish(supersample, jpeg_quality)
    if texels_per_square is not None and int(texels_per_square) < 1:
        raise VisionError(f"texels_per_square must be >= 1, got {texels_per_square}")
    if not 0.0 <= float(occlusion) < 1.0:
        raise VisionError(f"occlusion must be a fraction in [0, 1), got {occlusion}")
    w, h = camera.image_size
    rng = rng if rng is not None else np.random.default_rng()

    img: NDArray[np.float32]
    cam_in_board = -R.T @ t
    if cam_in_board[2] >= 0.0:  # behind the board or in its plane: nothing printed is visible
        img = np.full((h, w), background, dtype=np.float32)
    else:
        # texel size: about one texel per subsample at the board's centre
        ex0, ey0, ex1, ey1 = pat.extent
        unit = pat.texel_unit
        centre = R @ np.array([*pat.centre, 0.0]) + t
        depth = max(float(np.linalg.norm(centre)), 1e-6)
        footprint = depth / (0.5 * (camera.fx + camera.fy)) / ss
        longest = max(ex1 - ex0, ey1 - ey0)
        k_max = max(4, int(8000 * unit / longest))
        if texels_per_square is None:
            k = int(np.clip(round(unit / footprint), 4, k_max))
        else:
            k = int(np.clip(int(texels_per_square), 4, k_max))
        tex, x0, y0 = board_texture(pat, k, margin_squares)
        texel = unit / k
        if occlusion > 0:
            m = int(round((ex0 - x0) / texel))
            cut = m + int(round(float(occlusion) * (ex1 - ex0) / texel))
            tex = tex.copy()
            tex[:, :cut] = (background - black) / (white - black)
        img = _warp_plane(tex, x0, y0, texel, camera, R, t, ss, black, white, background)
    return _finish(img, blur_px, noise_std, jpeg_quality, rng)


def _check_pose(T_cw: NDArray[Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    T = np.asarray(T_cw, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise VisionError(f"T_cw: expected a finite 4x4 matrix, got shape {T.shape}")
    R, t = T[:3, :3], T[:3, 3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise VisionError("T_cw: the rotation part is not a rotation matrix")
    return R, t


def _check_finish(supersample: int, jpeg_quality: int | None) -> int:
    """The supersampling factor, after checking it and the JPEG quality."""
    ss = int(supersample)
    if ss < 1:
        raise VisionError(f"supersample must be >= 1, got {supersample}")
    if jpeg_quality is not None and not 1 <= int(jpeg_quality) <= 100:
        raise VisionError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
    return ss


def render_texture(
    texture: PlaneTexture,
    camera: Camera,
    T_cw: NDArray[Any],
    *,
    blur_px: float = 0.0,
    noise_std: float = 0.0,
    jpeg_quality: int | None = None,
    rng: np.random.Generator | None = None,
    supersample: int = 2,
    black: float = 25.0,
    white: float = 230.0,
    background: float = 110.0,
) -> NDArray[np.uint8]:
    """Grayscale uint8 image of a textured plane (z = 0 of its frame) at pose ``T_cw`` with the
    same camera model, blur, noise and JPEG as :func:`render`; outside the texture, and seen
    from behind, the ``background`` grey."""
    R, t = _check_pose(T_cw)
    ss = _check_finish(supersample, jpeg_quality)
    rng = rng if rng is not None else np.random.default_rng()
    w, h = camera.image_size
    img: NDArray[np.float32]
    if (-R.T @ t)[2] >= 0.0:
        img = np.full((h, w), background, dtype=np.float32)
    else:
        tex = np.asarray(texture.image, dtype=np.float32)
        img = _warp_plane(
            tex, texture.x0, texture.y0, texture.texel, camera, R, t, ss, black, white, background
        )
    return _finish(img, blur_px, noise_std, jpeg_quality, rng)


def _warp_plane(
    tex: NDArray[np.float32],
    x0: float,
    y0: float,
    texel: float,
    camera: Camera,
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    ss: int,
    black: float,
    white: float,
    background: float,
) -> NDArray[np.float32]:
    """The texture ``tex`` (in [0, 1], pixel (0, 0)'s edge at ``(x0, y0)`` on the plane z = 0)
    seen by ``camera`` at pattern-to-camera ``R, t``, supersampled ``ss`` times, in grey levels."""
    w, h = camera.image_size
    rays, ext = _rays(camera, ss)
    H = np.column_stack([R[:, 0], R[:, 1], t])  # board (X, Y, 1) -> normalised camera
    S = np.array([[1 / texel, 0, -x0 / texel - 0.5], [0, 1 / texel, -y0 / texel - 0.5], [0, 0, 1]])
    A = S @ np.linalg.inv(H)
    maps = cv2.perspectiveTransform(rays.reshape(-1, 1, 2), A).reshape(rays.shape)
    # rays that meet the plane behind the camera would map to a mirrored board: mask them
    r3 = R[:, 2]
    denom_sign = np.sign(r3 @ t)  # the plane is hit where (r3 . d) has the sign of (r3 . t)
    ok_corners = (ext @ r3[:2] + r3[2]) * denom_sign > 0
    sub = cv2.remap(
        tex,
        maps,
        None,
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=-1.0,
    )
    if not np.all(ok_corners):
        hit = (rays @ r3[:2].astype(np.float32) + np.float32(r3[2])) * denom_sign > 0
        sub[~hit] = -1.0
    bgmask = sub < 0
    sub = sub * np.float32(white - black) + np.float32(black)
    if np.any(bgmask):
        sub[bgmask] = background
    if ss > 1:
        return np.asarray(cv2.resize(sub, (w, h), interpolation=cv2.INTER_AREA), np.float32)
    return np.asarray(sub, np.float32)


def _finish(
    img: NDArray[np.float32],
    blur_px: float,
    noise_std: float,
    jpeg_quality: int | None,
    rng: np.random.Generator,
) -> NDArray[np.uint8]:
    """Blur, noise and JPEG of a rendered image in grey levels."""
    if blur_px > 0:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), float(blur_px)), np.float32)
    if noise_std > 0:
        img = img + rng.normal(0.0, float(noise_std), size=img.shape).astype(np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise VisionError("JPEG encoding failed")
        out = np.asarray(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE), dtype=np.uint8)
    return out
