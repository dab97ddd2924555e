"""Ground-truth scalar fields on a scene, one value per facet (paper §V: the SolidWorks thermal study).

- :func:`heat`: steady-state heat conduction on the surface shell with seeded heat sources and convective
  loss to ambient, solved with the cotangent (FEM) Laplacian — a physically plausible stand-in for the
  paper's thermal simulation.
- :func:`thermal`: the same shell in the sun on cool ground (sun-facing side warm, cold base, a few
  sources): broad gradients like a real thermal study of a tank or an aircraft.
- :func:`from_csv`: a thermal FEA export (``x,y,z,value`` point cloud) mapped onto the facets.
- :func:`gp`: a draw from the mesh GP itself (the mGP or Laplace–Beltrami Matérn prior with a chosen length
  scale), so that a mis-specified prior is testable (issue 16).

All but :func:`gp` are min-max normalised to [0, 1] as the paper does (unless asked not to); :func:`gp` is not
by default, so that it is an exact draw of the prior family with known σ_f², l and mean.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import robust_laplacian
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from ipp.scenes import Scene

CSV_COLUMNS = ("x", "y", "z", "value")
FAR_FRACTION = 0.05
"""Default limit of :func:`from_csv`: a facet centre farther than this fraction of the mesh's bounding-box
diagonal from every point means the cloud does not describe this mesh (typically wrong units)."""


class FieldError(ValueError):
    """A field input that cannot be used; the message names the value and what was expected."""


CONSTANT_RTOL = 1e-9
"""A field whose range is at most this fraction of its magnitude is constant (up to solver rounding)."""


def normalize(values: np.ndarray) -> np.ndarray:
    """Min-max normalise to [0, 1]; a constant field (within ``CONSTANT_RTOL``) becomes all zeros, rather
    than its rounding noise stretched to [0, 1]."""
    low, high = float(values.min()), float(values.max())
    if high - low <= CONSTANT_RTOL * max(abs(low), abs(high)):
        return np.zeros_like(values)
    return (values - low) / (high - low)


def _shell_temperature(scene: Scene, flux: np.ndarray, conductivity: float,
                       convection: float | np.ndarray) -> np.ndarray:
    """Steady temperature of the surface shell: solve ``(k L + M H) T = M q`` and average to facets.

    ``L`` and ``M`` are the cotangent Laplacian and lumped mass of robust-laplacian on the vertices, ``q`` the
    (V,) heat flux per unit area, ``H`` the convective loss to ambient 0 (a number or a (V,) array).

    Returns:
        (F,) temperature per facet: the mean of its three vertices.
    """
    stiffness, mass = robust_laplacian.mesh_laplacian(scene.vertices, scene.faces)
    loss = convection * mass if np.isscalar(convection) else sp.diags(convection * mass.diagonal())
    system = sp.csc_matrix(conductivity * stiffness + loss)
    return spla.spsolve(system, mass @ flux)[scene.faces].mean(axis=1)


def _spots(scene: Scene, rng: np.random.Generator, sources: int, width: float, strength: float = 1.0):
    """(V,) flux of ``sources`` Gaussian spots of ``width`` m at seeded mapped facet centres, strengths
    uniform in [0.5, 1] × ``strength``, and the (sources, 3) spot centres."""
    candidates = np.flatnonzero(scene.mapped)
    spots = scene.centers[rng.choice(candidates, size=min(sources, len(candidates)), replace=False)]
    strengths = strength * rng.uniform(0.5, 1.0, size=len(spots))
    squared = ((scene.vertices[:, None, :] - spots[None, :, :]) ** 2).sum(axis=2)  # (V, sources)
    return np.exp(-squared / (2 * width**2)) @ strengths, spots


def _check_positive(name: str, **values) -> None:
    for label, value in values.items():
        if not value > 0:
            raise FieldError(f"{name}: {label}={value!r}, expected a positive number")


def heat(scene: Scene, rng: int | np.random.Generator, sources: int = 3, source_width: float = 2.0,
         conductivity: float = 1.0, convection: float = 0.05, normalized: bool = True) -> np.ndarray:
    """Steady temperature of a thin conducting shell heated by ``sources`` Gaussian spots.

    Solves ``-k ΔT + h T = q`` on the surface (ambient 0) in weak form ``(k L + h M) T = M q``, with the
    cotangent Laplacian ``L`` and lumped mass ``M`` of robust-laplacian on the mesh vertices; a facet takes
    the mean of its three vertices. The heat decays over a length ``sqrt(k / h)`` (≈ 4.5 m by default, near
    the prior's length scale).
    Sources sit at the centres of mapped facets chosen by ``rng`` (a generator or seed), strengths uniform in [0.5, 1].
    Mostly cool with hot spots: normalised mean ≈ 0.2 on the tank (see :func:`thermal` for broad gradients).

    Returns:
        (F,) temperature per facet, min-max normalised to [0, 1] unless ``normalized=False``.
    """
    if sources < 1:
        raise FieldError(f"heat: sources={sources!r}, expected at least 1")
    _check_positive("heat", source_width=source_width, conductivity=conductivity, convection=convection)
    flux, _ = _spots(scene, np.random.default_rng(rng), sources, source_width)
    temperature = _shell_temperature(scene, flux, conductivity, convection)
    return normalize(temperature) if normalized else temperature


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """(3,) unit vector towards the sun, azimuth counter-clockwise from +x, elevation above the horizon."""
    elevation, azimuth = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])


def thermal(scene: Scene, rng: int | np.random.Generator, sun: float = 1.0, sun_elevation_min: float = 20.0,
            sun_elevation_max: float = 70.0, diffuse: float = 0.5, ground_cooling: float = 1.0,
            base_height: float = 1.0, sources: int = 3, source_strength: float = 1.0, source_width: float = 2.0,
            conductivity: float = 1.0, convection: float = 0.08, normalized: bool = True) -> np.ndarray:
    """Steady temperature of a shell in the sun on cool ground: broad gradients like a real thermal study.

    The same FEM shell solve as :func:`heat`, ``(k L + M H) T = M q`` (ambient 0), with
    - absorbed flux ``q = sun · max(0, n·s) + diffuse + spots``: direct sun on facets facing the seeded sun
      direction ``s`` (azimuth uniform in [0°, 360°), elevation uniform in [``sun_elevation_min``,
      ``sun_elevation_max``]°; no cast shadows), diffuse sky flux everywhere, and ``sources`` Gaussian
      spots as in :func:`heat` (strengths uniform in [0.5, 1] × ``source_strength``);
    - convective loss ``h(z) = convection + ground_cooling · exp(-(z - z_min) / base_height)``: the
      ground draws heat from the lowest ``base_height`` metres, so temperature rises smoothly with height.
    Facet flux is spread to vertices area-weighted (``M q`` is then the exact FEM load of a per-facet flux).
    ``rng`` draws the elevation, then the azimuth, then the sources (as :func:`heat` does).
    With the defaults on the tank (30 seeds, mapped facets): mean 0.56, sd 0.24, the lowest tenth of heights ≈ 0.15,
    the highest ≈ 0.84 — near the authors' SolidWorks tank (0.53, 0.22); :func:`heat` gives 0.23, 0.22.

    Returns:
        (F,) temperature per facet, min-max normalised to [0, 1] unless ``normalized=False``.
    """
    if sources < 0:
        raise FieldError(f"thermal: sources={sources!r}, expected a count >= 0")
    _check_positive("thermal", source_width=source_width, conductivity=conductivity, convection=convection,
                    base_height=base_height)
    for label, value in (("sun", sun), ("diffuse", diffuse), ("ground_cooling", ground_cooling),
                         ("source_strength", source_strength)):
        if not value >= 0:
            raise FieldError(f"thermal: {label}={value!r}, expected a number >= 0")
    if not 0 <= sun_elevation_min <= sun_elevation_max <= 90:
        raise FieldError(f"thermal: sun_elevation_min={sun_elevation_min!r}, sun_elevation_max="
                         f"{sun_elevation_max!r}, expected 0 <= min <= max <= 90 degrees")
    rng = np.random.default_rng(rng)
    towards_sun = sun_direction(rng.uniform(sun_elevation_min, sun_elevation_max), rng.uniform(0.0, 360.0))
    facet_flux = sun * np.maximum(0.0, scene.normals @ towards_sun) + diffuse  # (F,)
    weight = np.zeros(len(scene.vertices))
    np.add.at(weight, scene.faces.ravel(), np.repeat(scene.areas, 3))
    vertex_flux = np.zeros(len(scene.vertices))
    np.add.at(vertex_flux, scene.faces.ravel(), np.repeat(scene.areas * facet_flux, 3))
    flux = vertex_flux / weight
    if sources:
        flux = flux + _spots(scene, rng, sources, source_width, source_strength)[0]
    height = scene.vertices[:, 2] - scene.vertices[:, 2].min()
    loss = convection + ground_cooling * np.exp(-height / base_height)
    temperature = _shell_temperature(scene, flux, conductivity, loss)
    return normalize(temperature) if normalized else temperature


def _read_points(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise FieldError(f"field file {str(path)!r} does not exist")
    try:
        table = pd.read_csv(path, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise FieldError(f"field file {str(path)!r} is empty, expected a header x,y,z,value and rows") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as error:
        raise FieldError(f"field file {str(path)!r} is not a CSV: {str(error).splitlines()[0]}") from None
    table.columns = [str(column).strip().lower() for column in table.columns]
    missing = [column for column in CSV_COLUMNS if column not in table.columns]
    if missing:
        raise FieldError(f"field file {str(path)!r} lacks columns {missing}, expected header "
                         f"{','.join(CSV_COLUMNS)} (found {','.join(table.columns)})")
    if table.empty:
        raise FieldError(f"field file {str(path)!r} has no rows, expected at least one point")
    for column in CSV_COLUMNS:
        numbers = pd.to_numeric(table[column], errors="coerce")
        bad = numbers.isna() & table[column].notna()
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise FieldError(f"field file {str(path)!r} row {row + 2}: {column}={table[column].iloc[row]!r}, "
                             "expected a number")
        if not np.isfinite(numbers).all():
            row = int(np.flatnonzero(~np.isfinite(numbers))[0])
            raise FieldError(f"field file {str(path)!r} row {row + 2}: {column} is NaN/inf or blank, "
                             "expected a finite number")
        table[column] = numbers.astype(np.float64)
    return table


def from_csv(scene: Scene, path: str | Path, scale: float = 1.0, normalized: bool = True,
             max_distance: float | None = None) -> np.ndarray:
    """A facet field from an FEA point export with header ``x,y,z,value``.

    Coordinates times ``scale`` are metres in the scene's frame; each facet takes the value of the point
    nearest its centre (KD-tree). If some facet centre is farther than ``max_distance`` (default 5 % of the
    mesh's bounding-box diagonal) from every point, the cloud does not describe this mesh — usually wrong
    units or a wrong frame — and a :class:`FieldError` reports the largest distance.

    Returns:
        (F,) values, min-max normalised to [0, 1] unless ``normalized=False``.
    """
    path = Path(path)
    if not (np.isfinite(scale) and scale > 0):
        raise FieldError(f"from_csv: scale={scale!r}, expected a positive factor to metres")
    if max_distance is not None and not (np.isfinite(max_distance) and max_distance > 0):
        raise FieldError(f"from_csv: max_distance={max_distance!r}, expected a positive distance in m or null")
    table = _read_points(path)
    points = table[["x", "y", "z"]].to_numpy() * scale
    distances, nearest = cKDTree(points).query(scene.centers)
    limit = FAR_FRACTION * float(np.linalg.norm(np.ptp(scene.vertices, axis=0))) \
        if max_distance is None else max_distance
    if distances.max() > limit:
        raise FieldError(f"field file {str(path)!r}: a facet centre is {distances.max():.3g} m from the "
                         f"nearest point, expected at most {limit:.3g} m (wrong units? scale={scale})")
    values = table["value"].to_numpy()[nearest]
    return normalize(values) if normalized else values


GP_KERNELS = ("mgp", "lbmatern")
GP_JITTER = 1e-8
"""Relative jitter (× σ_f²) added to the diagonal of the GP prior before its Cholesky factor: the repaired mGP
matrix has eigenvalues clipped to exactly 0, which a Cholesky factorisation does not accept."""


def gp(scene: Scene, rng: int | np.random.Generator, lengthscale: float | None = None,
       variance: float | None = None, mean: float | None = None, kernel: str = "mgp", normalized: bool = False,
       cache: str | None = None, geodesic_method: str = "auto") -> np.ndarray:
    """A draw ``f = μ0 + L z`` from the mesh GP prior ``kernel`` (``"mgp"``: ``ipp.priors.mgp``, the geodesic
    Matérn 3/2 repaired to PSD; ``"lbmatern"``: ``ipp.priors.lbmatern``) with σ_f² ``variance``, length scale
    ``lengthscale`` m and constant mean ``mean`` (None: the prior defaults ``ipp.priors.VARIANCE``,
    ``LENGTHSCALE``, ``MEAN``). ``L`` is the Cholesky factor of the prior covariance + ``GP_JITTER``·σ_f²·I and
    ``z`` (F,) standard normal from ``rng`` (a generator or a seed). The covariance comes from the prior cache
    (``cache``; built on a miss). ``geodesic_method`` (``geodesic.method``) computes the mGP kernel's d_g, as for
    the map's own mGP prior; the Laplace–Beltrami kernel uses no geodesics, so it ignores the setting.

    Returns:
        (F,) values; min-max normalised to [0, 1] only if ``normalized=True`` (then σ_f² no longer describes it).
    """
    from ipp.priors import LENGTHSCALE, MEAN, VARIANCE, lbmatern, mgp

    if kernel not in GP_KERNELS:
        raise FieldError(f"gp: kernel={kernel!r}, expected one of {', '.join(GP_KERNELS)}")
    lengthscale = LENGTHSCALE if lengthscale is None else lengthscale
    variance = VARIANCE if variance is None else variance
    mean = MEAN if mean is None else mean
    _check_positive("gp", lengthscale=lengthscale, variance=variance)
    if not np.isfinite(mean):
        raise FieldError(f"gp: mean={mean!r}, expected a finite number")
    # σ_f² scales the unit-variance prior exactly (the PSD repair and lbmatern's normalisation commute with it),
    # and the unit matrices are the cache entries the in-flight learner reads too (ipp.learn)
    if kernel == "mgp":
        unit = mgp(scene, variance=1.0, lengthscale=float(lengthscale), cache=cache, geodesic_method=geodesic_method)
    else:
        unit = lbmatern(scene, variance=1.0, lengthscale=float(lengthscale), cache=cache)
    cov = float(variance) * unit.cov
    cov[np.diag_indices_from(cov)] += GP_JITTER * variance
    factor = np.linalg.cholesky(cov)
    values = float(mean) + factor @ np.random.default_rng(rng).standard_normal(scene.n_facets)
    return normalize(values) if normalized else values
