"""Procedural solid textures: hashed value noise, fractal noise and Worley (cellular) noise in 3-D.

Textures are functions of a point on the object (its own coordinates), never of the pixel, so both
cameras of the rig see the same skin, bark and leaf detail: stereo matching of the rendered pairs is
as well posed as on a real rig. Everything is vectorised over points ``(N, 3)`` and deterministic
for a ``seed``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hash01", "value_noise", "fbm", "worley", "Texture2D"]

_PRIMES = np.array([0x8DA6B343, 0xD8163841, 0xCB1AB31F], dtype=np.uint64)


def hash01(cells: np.ndarray, seed: int, salt: int = 0) -> np.ndarray:
    """Uniform pseudo-random numbers in [0, 1) for integer lattice cells ``(..., 3)``, one per cell."""
    c = cells.astype(np.int64).view(np.uint64)
    h = (c * _PRIMES).sum(-1, dtype=np.uint64)
    h ^= np.uint64((seed * 0x9E3779B1 + salt * 0x85EBCA77) & 0xFFFFFFFFFFFF)
    # splitmix64 finaliser: decorrelates neighbouring cells
    h ^= h >> np.uint64(30)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(27)
    h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0**53)


def value_noise(p: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] at points ``(N, 3)`` (lattice spacing 1): ``(N,)``."""
    i = np.floor(p)
    f = p - i
    f = f * f * (3.0 - 2.0 * f)  # smoothstep: C1 across cells
    i = i.astype(np.int64)
    out = np.zeros(len(p))
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1.0 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1.0 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1.0 - f[:, 2]
                out += wx * wy * wz * hash01(i + np.array([dx, dy, dz]), seed)
    return out


def fbm(p: np.ndarray, seed: int, octaves: int = 4, gain: float = 0.5) -> np.ndarray:
    """Fractal sum of :func:`value_noise` octaves (frequency doubling), rescaled to about [0, 1]: ``(N,)``."""
    out = np.zeros(len(p))
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        out += amp * value_noise(p * (2.0**o), seed + 7919 * o)
        norm += amp
        amp *= gain
    return out / norm


def worley(p: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cellular noise at points ``(N, 3)`` with one jittered feature point per unit cell.

    Returns:
        ``f1 (N,)`` and ``f2 (N,)``: distances to the nearest and second-nearest feature points, and
        ``offset (N, 3)``: the point minus its nearest feature point (the gradient direction of ``f1``).
    """
    base = np.floor(p).astype(np.int64)
    f1 = np.full(len(p), np.inf)
    f2 = np.full(len(p), np.inf)
    offset = np.zeros_like(p)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                cell = base + np.array([dx, dy, dz])
                jitter = np.stack([hash01(cell, seed, s) for s in (1, 2, 3)], -1)
                off = p - (cell + 0.15 + 0.7 * jitter)
                d = np.sqrt((off * off).sum(-1))
                nearer = d < f1
                f2 = np.where(nearer, f1, np.minimum(f2, d))
                f1 = np.where(nearer, d, f1)
                offset[nearer] = off[nearer]
    return f1, f2, offset


class Texture2D:
    """A periodic fractal noise image sampled bilinearly at scattered points: cheap 2-D texture lookups.

    Args:
        rng: generator for the noise.
        size: side of the periodic table (texels).
        octaves: fractal octaves (each doubles the frequency, halves the amplitude).
    """

    def __init__(self, rng: np.random.Generator, size: int = 128, octaves: int = 4) -> None:
        import cv2

        table = np.zeros((size, size), np.float32)
        amp, norm = 1.0, 0.0
        for o in range(octaves):
            n = max(2, size >> (octaves - 1 - o) >> 2)
            coarse = rng.random((n, n)).astype(np.float32)
            # wrap-padded bicubic upsampling keeps the table periodic
            pad = np.pad(coarse, 2, mode="wrap")
            up = cv2.resize(pad, ((n + 4) * size // n, (n + 4) * size // n), interpolation=cv2.INTER_CUBIC)
            off = 2 * size // n
            table += amp * up[off : off + size, off : off + size]
            norm += amp
            amp *= 0.5
        table /= norm
        self.table = (table - table.min()) / max(float(table.max() - table.min()), 1e-6)
        self.size = size

    def __call__(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Values in [0, 1] at texel coordinates ``u, v`` (any shape; the table repeats)."""
        x0 = np.floor(u)
        y0 = np.floor(v)
        fx, fy = u - x0, v - y0
        s = self.size
        x0 = x0.astype(np.int64) % s
        y0 = y0.astype(np.int64) % s
        x1, y1 = (x0 + 1) % s, (y0 + 1) % s
        t = self.table
        top = t[y0, x0] * (1 - fx) + t[y0, x1] * fx
        bot = t[y1, x0] * (1 - fx) + t[y1, x1] * fx
        return top * (1 - fy) + bot * fy
