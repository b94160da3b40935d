"""Grain size distributions (sieve curves) and the sampling of particle radii.

A sieve curve gives the **mass percent passing** ``M(a)`` over the mesh
aperture ``a`` [mm].  Between two sieves the curve is interpolated linearly
in ``ln a`` (the usual semi-log grading plot), so inside the interval
``[a_k, a_{k+1}]`` with mass fraction ``w_k = (M_{k+1} - M_k) / 100`` the
mass density is ``m(D) = w_k / (D ln(a_{k+1}/a_k))`` over the grain
diameter ``D``.

Sampling.  A grain of diameter D has mass ``∝ D^d`` (2D discs: area, 3D:
volume), so the *number* density is ``n(D) ∝ m(D) / D^d ∝ D^-(d+1)`` inside
each interval.  N diameters are drawn from ``n`` by inverse transform with
stratified uniforms ``u_i = (π(i) + U_i) / N`` (π a random permutation,
U_i uniform): every number quantile band holds one particle, which keeps the
sample's own mass curve close to ``M`` already for small N.  Radii are half
the diameters, in metres; the cell that holds the N primary particles is
scaled to them (``rve_gen.packing``), not the grains to the cell.

The built-in curve, :data:`QUARTZ_SAND`, is a medium-fine natural quartz
sand: the mid-points of the grading limits of ASTM C778 "graded sand"
(Ottawa silica sand, the standard sand of ASTM C109).  Source and points are
in its ``source`` attribute and in ``docs/generation.md``.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupler.errors import InputError


@dataclass(frozen=True, eq=False)
class SieveCurve:
    """A grain size distribution: mass percent passing over mesh aperture.

    Attributes
    ----------
    name : str
        Short name (stored in RVE metadata).
    aperture_mm : ndarray (K,)
        Mesh apertures, strictly increasing, > 0 [mm].
    passing_percent : ndarray (K,)
        Mass percent passing, non-decreasing, from 0 (finest) to 100 (coarsest) [%].
    source : str
        Where the points come from.
    """

    name: str
    aperture_mm: np.ndarray
    passing_percent: np.ndarray
    source: str = ""

    def __post_init__(self):
        a = np.array(self.aperture_mm, dtype=float)
        p = np.array(self.passing_percent, dtype=float)
        _check_points(a, p, self.name)
        for key, v in (("aperture_mm", a), ("passing_percent", p)):
            v.setflags(write=False)
            object.__setattr__(self, key, v)

    def passing(self, diameter_mm) -> np.ndarray:
        """Mass percent passing ``M(D)`` at diameters D [mm], linear in ln D [%]."""
        d = np.clip(np.asarray(diameter_mm, dtype=float), self.aperture_mm[0], self.aperture_mm[-1])
        return np.interp(np.log(d), np.log(self.aperture_mm), self.passing_percent)

    def number_weights(self, dimension: int = 2) -> np.ndarray:
        """Number fraction of grains in each sieve interval (sums to 1).

        ``∫ n(D) dD`` over ``[a_k, a_{k+1}]`` with ``n ∝ w_k D^-(d+1) / ln(a_{k+1}/a_k)``.
        """
        a, w, d = self.aperture_mm, np.diff(self.passing_percent) / 100.0, dimension
        raw = w / np.log(a[1:] / a[:-1]) * (a[:-1] ** -d - a[1:] ** -d) / d
        return raw / raw.sum()

    def diameters_from_quantiles(self, u: np.ndarray, dimension: int = 2) -> np.ndarray:
        """Inverse of the number CDF: diameters [mm] at number quantiles u in [0, 1)."""
        a, d = self.aperture_mm, dimension
        cdf = np.concatenate([[0.0], np.cumsum(self.number_weights(d))])
        k = np.clip(np.searchsorted(cdf, u, side="right") - 1, 0, len(a) - 2)
        # skip empty intervals (w_k = 0) that searchsorted may land on at their edge
        t = (u - cdf[k]) / np.where(cdf[k + 1] > cdf[k], cdf[k + 1] - cdf[k], 1.0)
        lo, hi = a[k] ** -d, a[k + 1] ** -d
        return (lo - t * (lo - hi)) ** (-1.0 / d)

    def as_metadata(self) -> dict:
        """Name, points and source, for RVE metadata (HDF5 attributes)."""
        return {
            "psd_name": self.name,
            "psd_aperture_mm": self.aperture_mm.copy(),
            "psd_passing_percent": self.passing_percent.copy(),
            "psd_source": self.source,
        }


def _check_points(a: np.ndarray, p: np.ndarray, name: str) -> None:
    if a.ndim != 1 or a.shape != p.shape or len(a) < 2:
        raise InputError(f"sieve curve {name!r}: needs at least two (aperture, passing) points")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(p))):
        raise InputError(f"sieve curve {name!r}: NaN or inf in the points")
    if np.any(a <= 0) or np.any(np.diff(a) <= 0):
        raise InputError(f"sieve curve {name!r}: apertures must be > 0 and strictly increasing")
    if np.any(np.diff(p) < 0) or p[0] != 0.0 or p[-1] != 100.0:
        raise InputError(f"sieve curve {name!r}: passing must rise monotonically from 0 to 100 %")


#: ASTM C778 graded sand (natural silica sand, Ottawa, Illinois): mid-points of the
#: specified percent passing, 1.18 mm 100, 600 µm 96-100, 425 µm 65-75,
#: 300 µm 20-30, 150 µm 0-4; plus 0 % at 75 µm (No. 200), an assumption (washed sand).
QUARTZ_SAND = SieveCurve(
    name="quartz_sand_astm_c778_graded",
    aperture_mm=np.array([0.075, 0.150, 0.300, 0.425, 0.600, 1.180]),
    passing_percent=np.array([0.0, 2.0, 25.0, 70.0, 98.0, 100.0]),
    source=(
        "ASTM C778 'graded sand' (natural quartz/silica sand, Ottawa IL): mid-points of the "
        "grading limits 1.18 mm 100 %, 0.600 mm 96-100 %, 0.425 mm 65-75 %, 0.300 mm 20-30 %, "
        "0.150 mm 0-4 %; 0 % at 0.075 mm (No. 200 sieve) assumed"
    ),
)


def load_sieve_curve(path: str | os.PathLike) -> SieveCurve:
    """Read a sieve curve from CSV: ``aperture_mm, passing_percent`` per line.

    Blank lines and ``#`` comments are skipped; one header line of non-numbers
    is allowed.  The rows may run from fine to coarse or from coarse to fine.

    Raises
    ------
    InputError
        One line naming the file and the offending line: non-numeric values,
        a wrong number of columns, aperture <= 0, passing outside 0-100 %,
        apertures not strictly monotone, passing not monotone with aperture,
        or a curve that does not start at 0 % / end at 100 %.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a sieve curve file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read sieve curve ({exc.__class__.__name__})") from None
    rows = _parse_rows(text, str(path))
    if len(rows) < 2:
        raise InputError(f"{path}: a sieve curve needs at least two points, found {len(rows)}")
    _check_monotone(rows, str(path))
    rows.sort(key=lambda r: r[1])
    lo, hi = rows[0], rows[-1]
    if lo[2] != 0.0:
        raise InputError(
            f"{path}:{lo[0]}: the finest aperture must have 0 % passing "
            f"(got {lo[2]:g} %); add the aperture below which nothing passes"
        )
    if hi[2] != 100.0:
        raise InputError(
            f"{path}:{hi[0]}: the coarsest aperture must have 100 % passing (got {hi[2]:g} %)"
        )
    return SieveCurve(
        path.stem,
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        source=f"user CSV {path.name}",
    )


def _parse_rows(text: str, src: str) -> list[tuple[int, float, float]]:
    """(line number, aperture, passing) of every data line, values range-checked."""
    rows = []
    for lineno, fields in enumerate(csv.reader(text.splitlines()), start=1):
        fields = [f.strip() for f in fields]
        if not fields or not any(fields) or fields[0].startswith("#"):
            continue
        if len(fields) != 2:
            raise InputError(
                f"{src}:{lineno}: expected 2 columns (aperture_mm, passing_percent), "
                f"got {len(fields)}"
            )
        try:
            a, p = float(fields[0]), float(fields[1])
        except ValueError:
            if not rows and lineno == _first_data_line(text):
                continue  # header
            raise InputError(f"{src}:{lineno}: non-numeric value in {','.join(fields)!r}") from None
        if not (np.isfinite(a) and np.isfinite(p)):
            raise InputError(f"{src}:{lineno}: NaN or inf")
        if a <= 0.0:
            raise InputError(f"{src}:{lineno}: aperture must be > 0 mm, got {a:g}")
        if not 0.0 <= p <= 100.0:
            raise InputError(f"{src}:{lineno}: passing must lie in 0-100 %, got {p:g}")
        rows.append((lineno, a, p))
    return rows


def _first_data_line(text: str) -> int:
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if s and not s.startswith("#"):
            return lineno
    return 0


def _check_monotone(rows, src: str) -> None:
    """Apertures strictly monotone in file order; passing monotone the same way."""
    sign = np.sign(rows[1][1] - rows[0][1])
    for prev, cur in zip(rows, rows[1:], strict=False):
        da, dp = cur[1] - prev[1], cur[2] - prev[2]
        if da == 0.0 or np.sign(da) != sign:
            raise InputError(
                f"{src}:{cur[0]}: apertures must be strictly "
                f"{'increasing' if sign > 0 else 'decreasing'} "
                f"({prev[1]:g} then {cur[1]:g} mm)"
            )
        if dp * sign < 0.0:
            raise InputError(
                f"{src}:{cur[0]}: passing must not fall as the aperture grows "
                f"({prev[2]:g} % at {prev[1]:g} mm, {cur[2]:g} % at {cur[1]:g} mm)"
            )


def sample_radii(
    curve: SieveCurve, n: int, rng: np.random.Generator, dimension: int = 2
) -> np.ndarray:
    """N radii [m] whose mass (2D: area) distribution follows ``curve``.

    Stratified inverse-transform sampling of the number density (module
    docstring); the order of the returned radii is random.
    """
    if n < 1:
        raise InputError(f"number of particles must be >= 1, got {n}")
    u = (rng.permutation(n) + rng.random(n)) / n
    return 0.5e-3 * curve.diameters_from_quantiles(u, dimension)


def sample_passing(radii: np.ndarray, aperture_mm, dimension: int = 2) -> np.ndarray:
    """Mass percent passing of a sample of radii [m] at apertures [mm] (grain passes if D <= a)."""
    D = 2e3 * np.asarray(radii, dtype=float)
    mass = D**dimension
    a = np.asarray(aperture_mm, dtype=float)
    return 100.0 * (mass[None, :] * (D[None, :] <= a[:, None])).sum(axis=1) / mass.sum()
