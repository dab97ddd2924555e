"""Make the example's inputs once: ``part.stl`` (a pump housing, a few hundred facets) and ``field.csv`` (a
temperature export at its surface, header ``x,y,z,value``). Run ``python make_part.py`` in this folder; the
files it writes are shipped, so the example does not need it (it is how they were made, and a template for
your own).

The part: a 10 m × 6 m × 2 m base with a vertical housing of radius 2.5 m on top (7 m tall in all), united
with manifold3d and subdivided to edges of at most 3 m. The field: an FEA-like node cloud (the surface
subdivided to 1 m edges, one node per triangle centre) with 20 °C ambient, a 60 °C hot spot on the housing
facing −x and a mild rise with height: what an inspection flight would map.
"""

from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
HOT_SPOT = np.array([-2.5, 0.0, 5.0])  # m, on the housing's −x side
HOT_RADIUS = 1.5  # m, its Gaussian width


def part() -> trimesh.Trimesh:
    """The pump housing (metres, z up, resting on z = 0)."""
    base = trimesh.creation.box(extents=(10.0, 6.0, 2.0))
    base.apply_translation((0.0, 0.0, 1.0))
    housing = trimesh.creation.cylinder(radius=2.5, height=5.2, sections=16)
    housing.apply_translation((0.0, 0.0, 1.9 + 2.6))  # 0.1 m into the base: a clean union
    mesh = trimesh.boolean.union([base, housing], engine="manifold")
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=3.0)
    return trimesh.Trimesh(vertices, faces, process=True)


def temperature(points: np.ndarray) -> np.ndarray:
    """(N,) °C at ``points`` (N, 3): ambient 20 °C + a Gaussian hot spot of 60 °C + 1 °C per m of height."""
    squared = np.sum((points - HOT_SPOT) ** 2, axis=1)
    return 20.0 + 60.0 * np.exp(-squared / (2 * HOT_RADIUS**2)) + points[:, 2]


def main() -> None:
    mesh = part()
    mesh.export(HERE / "part.stl")
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=1.0)
    nodes = vertices[faces].mean(axis=1)
    table = np.column_stack([nodes, temperature(nodes)])
    np.savetxt(HERE / "field.csv", table, delimiter=",", header="x,y,z,value", comments="", fmt="%.4f")
    print(f"part.stl: {len(mesh.faces)} facets, watertight {mesh.is_watertight}; field.csv: {len(nodes)} nodes")


if __name__ == "__main__":
    main()
