"""Procedural textures of the demo homes: wood, tiles, carpet, plaster, fabric, stone, swatches and paintings.

Every texture carries visible detail at several scales (grain, grout, speckles, blotches) so that feature matching
(COLMAP) finds key points on renders. All of it is numpy on a seeded generator: same seed, same pixels.
Images are uint8 (H, W, 3), row 0 = top, sRGB.

Two textures are atlases of 4 x 4 cells rather than tiling patterns: ``swatches`` (colours/patterns for small
objects and books, one cell per object) and ``paintings`` (pictures on the walls; the last cell is a window view).
"""
from __future__ import annotations

import numpy as np

TILING = ("wood_floor", "tiles", "carpet", "plaster", "plaster_white", "wood", "fabric", "stone")
ATLASES = ("swatches", "paintings")
NAMES = TILING + ATLASES
ATLAS_CELLS = 4  # the atlases are 4 x 4 cells
WINDOW_CELL = ATLAS_CELLS * ATLAS_CELLS - 1  # the paintings cell that shows a window view


def fft_noise(rng: np.random.Generator, shape: tuple[int, int], fmin: float, fmax: float, power: float = 1.0) -> np.ndarray:
    """Tileable band-limited noise in [-1, 1]: random phases, amplitude ~ 1/f**power between fmin and fmax cycles."""
    h, w = shape
    small = 1 << max(4, int(np.ceil(np.log2(max(4.0 * fmax, 1.0)))))
    if small < min(h, w) and h == w:  # band-limited well below the image size: make it small, scale it up
        import cv2

        return cv2.resize(fft_noise(rng, (small, small), fmin, fmax, power), (w, h), interpolation=cv2.INTER_CUBIC)
    fy = np.fft.fftfreq(h)[:, None] * h
    fx = np.fft.rfftfreq(w)[None, :] * w
    f = np.sqrt(fx * fx + fy * fy)
    amp = np.where((f >= fmin) & (f <= fmax), 1.0 / np.maximum(f, 1.0) ** power, 0.0)
    spec = amp * np.exp(2j * np.pi * rng.random(amp.shape))
    img = np.fft.irfft2(spec, s=(h, w))
    m = np.abs(img).max()
    return (img / m if m > 0 else img).astype(np.float32)


def _to_u8(rgb: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def _tint(base, shade: np.ndarray) -> np.ndarray:
    """base colour (3,) times a shade map (H, W) -> (H, W, 3) float."""
    return shade[..., None] * np.asarray(base, np.float32)[None, None, :]


def wood_floor(rng, s):
    planks = 8
    ph = s // planks
    y, x = np.mgrid[0:s, 0:s].astype(np.float32)
    row = (y // ph).astype(int)
    img = np.zeros((s, s), np.float32)
    grain = fft_noise(rng, (s, s), 1, s / 8)
    streak = fft_noise(rng, (s // 16, s), 2, s / 4)  # long streaks along x
    streak = np.repeat(streak, 16, axis=0)[:s]
    tone = 0.8 + 0.35 * rng.random(planks * 3)
    joints = rng.random(planks) * s
    for r in range(planks):
        band = row == r
        seg = ((x[band] + joints[r]) % s) // (s / 2)  # two planks per row, staggered
        img[band] = tone[r * 3 + seg.astype(int)]
    img *= 1.0 + 0.18 * streak + 0.08 * grain
    gap = ((y % ph) < max(1, s // 256)) | ((((x + joints[row]) % (s / 2)) < max(1, s // 256)))
    img[gap] *= 0.45
    rad = s / 90
    half = int(3 * rad * 2) + 1
    for ky, kx in (rng.random((s // 64 + 4, 2)) * (s - 2 * half) + half).astype(int):
        win = (slice(ky - half, ky + half), slice(kx - half, kx + half))
        d = np.hypot(y[win] - ky, (x[win] - kx) * 0.5)
        img[win] *= 1.0 - 0.35 * np.exp(-((d / rad) ** 2))
    return _to_u8(_tint((168, 118, 72), img))


def tiles(rng, s):
    n = 8
    ts = s / n
    y, x = np.mgrid[0:s, 0:s].astype(np.float32)
    tid = (y // ts).astype(int) * n + (x // ts).astype(int)
    tone = 0.85 + 0.2 * rng.random(n * n)
    shade = tone[tid] * (1.0 + 0.12 * fft_noise(rng, (s, s), 4, s / 4, 0.5))
    speck = rng.random((s, s)) < 0.004
    shade[speck] *= 0.6
    g = max(2, s // 128)
    grout = ((y % ts) < g) | ((x % ts) < g)
    base = np.array([214, 208, 196], np.float32)
    img = _tint(base, shade)
    img[grout] = np.array([120, 115, 110], np.float32) * (0.9 + 0.2 * rng.random((int(grout.sum()), 1)))
    return _to_u8(img)


def carpet(rng, s):
    fine = fft_noise(rng, (s, s), s / 8, s / 2, 0.0)
    mid = fft_noise(rng, (s, s), 3, s / 16)
    shade = 0.85 + 0.12 * fine + 0.2 * mid
    y, x = np.mgrid[0:s, 0:s]
    pattern = (((x // (s // 8)) + (y // (s // 8))) % 2) * 0.08  # faint woven checks
    return _to_u8(_tint((96, 112, 138), shade + pattern))


def plaster(rng, s, base=(206, 194, 174)):
    blotch = fft_noise(rng, (s, s), 1, 12, 1.0)
    stucco = fft_noise(rng, (s, s), s / 16, s / 3, 0.3)
    mid = fft_noise(rng, (s, s), 12, s / 16, 0.8)
    shade = 0.88 + 0.14 * blotch + 0.14 * mid + 0.12 * stucco
    specks = rng.random((s, s)) < 0.004
    shade[specks] -= 0.3
    return _to_u8(_tint(base, shade))


def wood(rng, s):
    y, x = np.mgrid[0:s, 0:s].astype(np.float32)
    warp = fft_noise(rng, (s, s), 1, 6)
    rings = np.sin((y / s * 40.0 + 6.0 * warp) * np.pi)
    fine = fft_noise(rng, (s // 32, s), 2, s / 3)
    fine = np.repeat(fine, 32, axis=0)[:s]
    shade = 0.8 + 0.12 * rings + 0.12 * fine
    return _to_u8(_tint((122, 78, 44), shade))


def fabric(rng, s):
    y, x = np.mgrid[0:s, 0:s].astype(np.float32)
    period = max(4, s // 128)
    weave = 0.06 * (np.sin(2 * np.pi * x / period) * np.sin(2 * np.pi * y / period))
    mott = fft_noise(rng, (s, s), 2, s / 8)
    stripes = 0.1 * (((x // (s // 16)) % 4) == 0)
    shade = 0.85 + weave + 0.15 * mott + stripes
    return _to_u8(_tint((150, 72, 60), shade))


def stone(rng, s):
    base = fft_noise(rng, (s, s), 2, s / 6, 0.7)
    grains = fft_noise(rng, (s, s), s / 8, s / 2, 0.0)
    shade = 0.75 + 0.15 * base + 0.15 * grains
    img = _tint((150, 146, 140), shade)
    for colour, p in (((40, 38, 36), 0.01), ((235, 230, 225), 0.006), ((120, 80, 60), 0.004)):
        m = rng.random((s, s)) < p
        img[m] = colour
    return _to_u8(img)


def _cells(s):
    c = s // ATLAS_CELLS
    return c, [(i // ATLAS_CELLS * c, i % ATLAS_CELLS * c) for i in range(ATLAS_CELLS * ATLAS_CELLS)]


def swatches(rng, s):
    """Sixteen object finishes: saturated colours, each with its own pattern (stripes, dots, noise, labels)."""
    c, cells = _cells(s)
    img = np.zeros((s, s, 3), np.float32)
    y, x = np.mgrid[0:c, 0:c].astype(np.float32)
    for i, (r0, c0) in enumerate(cells):
        hue = rng.random(3) * 200 + 40
        noise = fft_noise(rng, (c, c), 2, c / 4)
        kind = i % 4
        if kind == 0:
            pat = 0.15 * (((x // max(2, c // 10)) % 2) == 0)
        elif kind == 1:
            pat = 0.25 * ((np.hypot((x % (c / 6)) - c / 12, (y % (c / 6)) - c / 12)) < c / 30)
        elif kind == 2:
            pat = 0.2 * (np.abs(((y / c) * 5) % 1 - 0.5) < 0.08)
        else:
            pat = 0.2 * (((x + y) // max(2, c // 12)) % 2)
        shade = 0.8 + pat + 0.15 * noise
        cell = _tint(hue, shade)
        # a light "label" band with dark marks: book titles, bottle labels, box prints
        band = (y > c * 0.4) & (y < c * 0.6)
        cell[band] = cell[band] * 0.3 + 170
        marks = band & (rng.random((c, c)) < 0.08)
        cell[marks] = 30
        img[r0:r0 + c, c0:c0 + c] = cell
    return _to_u8(img)


def paintings(rng, s):
    """Fifteen abstract paintings (rectangles, discs, strokes over noise) and a window view (sky, trees)."""
    c, cells = _cells(s)
    img = np.zeros((s, s, 3), np.float32)
    y, x = np.mgrid[0:c, 0:c].astype(np.float32)
    for i, (r0, c0) in enumerate(cells):
        if i == WINDOW_CELL:
            sky = np.stack([140 + 60 * (y / c), 180 + 40 * (y / c), 235 + 0 * y], -1)
            trees = (y / c) > 0.55 + 0.15 * fft_noise(rng, (c, c), 1, 8)[0:1, :]
            leaf = fft_noise(rng, (c, c), 4, c / 4)
            sky[trees] = np.stack([50 + 30 * leaf, 100 + 40 * leaf, 40 + 20 * leaf], -1)[trees]
            frame = (x < c * 0.04) | (x > c * 0.96) | (y < c * 0.04) | (y > c * 0.96) | (np.abs(x - c / 2) < c * 0.02)
            sky[frame] = 235
            img[r0:r0 + c, c0:c0 + c] = sky
            continue
        cell = _tint(rng.random(3) * 155 + 100, 0.8 + 0.2 * fft_noise(rng, (c, c), 1, 16))
        for _ in range(12):
            col = rng.random(3) * 255
            if rng.random() < 0.5:
                a, b = np.sort(rng.random(2) * c), np.sort(rng.random(2) * c)
                m = (y >= a[0]) & (y < a[1]) & (x >= b[0]) & (x < b[1])
            else:
                cy, cx, r = rng.random(3) * np.array([c, c, c / 4])
                m = np.hypot(y - cy, x - cx) < r
            cell[m] = cell[m] * 0.3 + col * 0.7
        frame = (x < c * 0.05) | (x > c * 0.95) | (y < c * 0.05) | (y > c * 0.95)
        cell[frame] = (60, 40, 25)
        img[r0:r0 + c, c0:c0 + c] = cell
    return _to_u8(img)


_MAKERS = {
    "wood_floor": wood_floor,
    "tiles": tiles,
    "carpet": carpet,
    "plaster": plaster,
    "plaster_white": lambda rng, s: plaster(rng, s, base=(232, 230, 224)),
    "wood": wood,
    "fabric": fabric,
    "stone": stone,
    "swatches": swatches,
    "paintings": paintings,
}


PATTERN_MAX = 1024  # patterns are drawn at most this size; larger textures are scaled up and get a fine grain


def make_textures(size: int, seed: int) -> dict[str, np.ndarray]:
    """All textures of a home, ``size`` x ``size`` pixels each, keyed by material name (order of NAMES)."""
    import cv2

    out = {}
    base = min(size, PATTERN_MAX)
    for k, name in enumerate(NAMES):
        rng = np.random.default_rng([seed, k])
        img = _MAKERS[name](rng, base)
        if size > base:
            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_CUBIC)
            grain = rng.integers(-6, 7, size=(size, size, 1), dtype=np.int16)
            img = np.clip(img.astype(np.int16) + grain, 0, 255).astype(np.uint8)
        out[name] = img
    return out


def atlas_cell_uv(cell: int) -> tuple[float, float, float, float]:
    """(u0, v0, u1, v1) of an atlas cell in glTF UV (v down from the top of the image), inset by 2 %."""
    r, c = divmod(cell, ATLAS_CELLS)
    w = 1.0 / ATLAS_CELLS
    m = 0.02 * w
    return c * w + m, r * w + m, (c + 1) * w - m, (r + 1) * w - m
