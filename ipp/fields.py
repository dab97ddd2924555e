"""Ground-truth scalar fields on a scene, one value per facet (paper §V: the SolidWorks thermal study).

- :func:`heat`: steady-state heat conduction on the surface shell with seeded heat sources and convective
  loss to ambient, solved with the cotangent (FEM) Laplacian — a physically plausible stand-in for the
  paper's thermal simulation.
- :func:`from_csv`: a thermal FEA export (``x,y,z,value`` point cloud) mapped onto the facets.

Both are min-max normalised to [0, 1] as the paper does (unless asked not to).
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


def normalize(values: np.ndarray) -> np.ndarray:
    """Min-max normalise to [0, 1]; a constant field becomes all zeros."""
    low, high = float(values.min()), float(values.max())
    return np.zeros_like(values) if high - low <= 0 else (values - low) / (high - low)


def heat(scene: Scene, seed: int | np.random.Generator, sources: int = 3, source_width: float = 2.0,
         conductivity: float = 1.0, convection: float = 0.05, normalized: bool = True) -> np.ndarray:
    """Steady temperature of a thin conducting shell heated by ``sources`` Gaussian spots.

    Solves ``-k ΔT + h T = q`` on the surface (ambient 0) in weak form ``(k L + h M) T = M q``, with the
    cotangent Laplacian ``L`` and lumped mass ``M`` of robust-laplacian on the mesh vertices; a facet takes
    the mean of its three vertices. The heat decays over a length ``sqrt(k / h)`` (≈ 4.5 m by default, near
    the prior's length scale).
    Sources sit at the centres of mapped facets chosen by ``seed``, strengths uniform in [0.5, 1].

    Returns:
        (F,) temperature per facet, min-max normalised to [0, 1] unless ``normalized=False``.
    """
    if sources < 1:
        raise FieldError(f"heat: sources={sources!r}, expected at least 1")
    for label, value in (("source_width", source_width), ("conductivity", conductivity),
                         ("convection", convection)):
        if not value > 0:
            raise FieldError(f"heat: {label}={value!r}, expected a positive number")
    rng = np.random.default_rng(seed)
    candidates = np.flatnonzero(scene.mapped)
    spots = scene.centers[rng.choice(candidates, size=min(sources, len(candidates)), replace=False)]
    strengths = rng.uniform(0.5, 1.0, size=len(spots))
    stiffness, mass = robust_laplacian.mesh_laplacian(scene.vertices, scene.faces)
    squared = ((scene.vertices[:, None, :] - spots[None, :, :]) ** 2).sum(axis=2)  # (V, sources)
    flux = np.exp(-squared / (2 * source_width**2)) @ strengths
    system = sp.csc_matrix(conductivity * stiffness + convection * mass)
    temperature = spla.spsolve(system, mass @ flux)[scene.faces].mean(axis=1)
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
