"""Interactive viewer of one trial: `python -m analysis.view RESULTS_DIR (--stem STEM | --planner P --trial I) --out
trial.html`.

One self-contained HTML file (plotly.js inlined, works offline): the mesh coloured by ground truth, map mean,
variance or absolute error (a selector), a slider over every image of the mission, the flown trajectory with the
camera pose and view frustum at the selected image and the facets that image saw (cyan), and the Tr(P) / RMSE
curves with a cursor at the image's time. The page's URL fragment sets the start state
(``trial.html#image=3&color=variance``).

Reads the trial's records and its `_aux/` files (`analysis.load`): the mesh, the flown path, the per-image frames
(`<stem>.frames.parquet`: float32 map mean / variance after the kept images, see `ipp.frames`) and the facets
each image saw (`<stem>.seen.parquet`). With `records.frames=N` (or a size cap) only some images have a map
frame: the viewer shows, at image k, the latest kept frame at or before k, and says so.
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import plotly.colors as pc
import plotly.graph_objects as go
import pyarrow.parquet as pq
from plotly.subplots import make_subplots

from . import cli, load


def _scale(colors: list[str]) -> list[list]:
    """A plotly colour scale as explicit [position, colour] pairs (plotly.js knows only some scales by name)."""
    return [[i / (len(colors) - 1), c] for i, c in enumerate(colors)]


COLORS = {"truth": ("ground truth", _scale(pc.sequential.Viridis)), "mean": ("map mean", _scale(pc.sequential.Viridis)),
          "variance": ("map variance", _scale(pc.sequential.Plasma)),
          "error": ("|mean − truth|", _scale(pc.sequential.Inferno))}
"""Colour modes of the selector: label and colour scale. Truth and mean share one scale (comparable)."""
SEEN_COLOR = "#00e5ff"  # cyan: in none of the colour scales
SEEN_OFFSET = 0.03  # m: the seen-facets overlay sits this far out along each facet's normal (no z-fighting)
CAMERA = {"pitch_deg": 15.0, "fov_h_deg": 60.0, "fov_v_deg": 60.0, "max_range": 8.0}
"""Camera defaults (conf/sensor/camera.yaml) when a trial's config does not record them."""


class ViewError(cli.InputError):
    """Bad input for the viewer (one line, exit 2)."""


# --- reading -------------------------------------------------------------------------------------------------


def find_stem(results_dir: str | Path, planner: str | None = None, trial: int | None = None,
              **choices: str | None) -> str:
    """The stem of the one trial file whose planner, trial and other given choices match; ViewError naming the
    candidates when none or several do."""
    wanted = {"planner": planner, "trial": trial, **choices}
    wanted = {k: v for k, v in wanted.items() if v is not None}
    matches = []
    for path in load.trial_files(results_dir):
        row = pq.read_table(path, columns=[*load.CHOICES, "trial"]).slice(0, 1).to_pylist()
        if row and all(str(row[0].get(k)) == str(v) for k, v in wanted.items()):
            matches.append(path.stem)
    if len(matches) != 1:
        what = ", ".join(f"{k}={v}" for k, v in wanted.items())
        found = f"{len(matches)} match: {', '.join(matches[:4])}{' ...' if len(matches) > 4 else ''}" if matches \
            else "none matches"
        raise ViewError(f"{what}: expected one trial in {results_dir}, {found} (give --stem, or more of "
                        "--experiment/--scene/--field/--prior)")
    return matches[0]


def trial_file(results_dir: str | Path, stem: str) -> Path:
    for path in load.trial_files(results_dir):
        if path.stem == stem:
            return path
    raise ViewError(f"--stem {stem!r}: no trial file {stem}.parquet in {results_dir}")


def read_frames(aux_dir: Path, stem: str) -> dict:
    """A trial's per-image frames: times (K,), kept (M,) image indices, mean / variance (M, F) float32, and the
    ragged facets seen (seen (S,) int32, offsets (K + 1,)). ViewError when the files are missing (a trial from
    before frames were recorded: rerun it)."""
    frames, seen = aux_dir / f"{stem}.frames.parquet", aux_dir / f"{stem}.seen.parquet"
    missing = [p.name for p in (frames, seen) if not p.is_file()]
    if missing:
        raise ViewError(f"trial {stem}: missing {', '.join(missing)} in {aux_dir} (recorded before per-image frames; "
                        "rerun the trial with rerun_stale=true or into a new results dir)")
    meta = load.read_metadata(frames)
    table = pq.read_table(frames)
    order = np.argsort(table.column("facet").to_numpy())
    kept = np.asarray(meta["kept"], dtype=np.int64)
    mean = np.stack([table.column(f"mean_{k:03d}").to_numpy()[order] for k in kept]).astype(np.float32)
    variance = np.stack([table.column(f"var_{k:03d}").to_numpy()[order] for k in kept]).astype(np.float32)
    times = np.asarray(meta["times"], dtype=np.float64)
    pairs = pq.read_table(seen).to_pandas().sort_values(["image", "facet"], kind="stable")
    counts = np.bincount(pairs["image"].to_numpy(), minlength=len(times))
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return {"times": times, "kept": kept, "mean": mean, "variance": variance,
            "seen": pairs["facet"].to_numpy().astype(np.int32), "offsets": offsets}


def _vertices(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertices of a triangle soup (F, 3, 3): (V, 3) positions and (F, 3) indices (corners equal to 1 µm)."""
    corners = triangles.reshape(-1, 3)
    unique, inverse = np.unique(np.round(corners, 6), axis=0, return_inverse=True)
    return unique, inverse.reshape(-1, 3)


def camera_axes(yaw: np.ndarray, pitch_deg: float) -> np.ndarray:
    """(K, 3, 3) rows forward (optical axis, pitched down), left, up of a body-fixed camera at ``yaw`` (K,) rad:
    the frame of ``ipp.sensors.Camera.axes``."""
    pitch = math.radians(pitch_deg)
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), math.cos(pitch), math.sin(pitch)
    forward = np.stack([cy * cp, sy * cp, np.full_like(yaw, -sp)], axis=-1)
    left = np.stack([-sy, cy, np.zeros_like(yaw)], axis=-1)
    return np.stack([forward, left, np.cross(forward, left)], axis=-2)


def frustums(poses: np.ndarray, camera: dict) -> np.ndarray:
    """(K, 12, 3) polyline of each image's view frustum to ``max_range`` (the far rectangle and the 4 edges from
    the apex), poses (K, 4) [x, y, z, yaw]."""
    axes = camera_axes(poses[:, 3], camera["pitch_deg"])
    th, tv = math.tan(math.radians(camera["fov_h_deg"]) / 2), math.tan(math.radians(camera["fov_v_deg"]) / 2)
    signs = [(1, 1), (-1, 1), (-1, -1), (1, -1)]
    corners = [axes[:, 0] + a * th * axes[:, 1] + b * tv * axes[:, 2] for a, b in signs]
    corners = [poses[:, None, :3] + camera["max_range"] * c[:, None] / np.linalg.norm(c, axis=-1)[:, None, None]
               for c in corners]
    apex = poses[:, None, :3]
    c1, c2, c3, c4 = corners
    return np.concatenate([apex, c1, c2, c3, c4, c1, apex, c2, apex, c3, apex, c4], axis=1)


def _b64(array: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode()


# --- the page ------------------------------------------------------------------------------------------------


def viewer_data(results_dir: str | Path, stem: str) -> dict:
    """Everything the page shows, from the records and `_aux/` files of trial ``stem``."""
    path = trial_file(results_dir, stem)
    records = load.read_trial(path).sort_values("t", kind="stable").reset_index(drop=True)
    meta = load.read_metadata(path)
    aux = load.aux_files(results_dir, stem)
    if aux.maps is None or aux.scene is None or aux.path is None:
        raise ViewError(f"trial {stem}: missing aux file(s) {', '.join(aux.missing())} in _aux/")
    mesh = load.read_scene(aux.scene)
    maps, _ = load.read_maps(aux.maps)
    truth = maps.set_index("facet").reindex(mesh.facet)["truth"].to_numpy(dtype=np.float64)
    frames = read_frames(aux.maps.parent, stem)
    n_images = len(frames["times"])
    if n_images != len(records):
        raise ViewError(f"trial {stem}: {n_images} frames but {len(records)} records (files of different runs?)")
    sensor = (meta.get("config") or {}).get("sensor") or {}
    camera = {k: float(sensor.get(k, v)) for k, v in CAMERA.items()}
    return {"stem": stem, "records": records, "meta": meta, "mesh": mesh, "truth": truth, "frames": frames,
            "path": load.read_path(aux.path), "camera": camera}


def _scales(data: dict) -> dict[str, list[float]]:
    """Fixed colour ranges per mode over the mapped facets and every frame (so the slider shows change)."""
    mapped, frames, truth = data["mesh"].mapped, data["frames"], data["truth"]
    mean, var = frames["mean"][:, mapped], frames["variance"][:, mapped]
    lo, hi = float(np.nanmin(truth[mapped])), float(np.nanmax(truth[mapped]))
    err = np.abs(mean - truth[mapped][None].astype(np.float32))
    def top(a):
        return float(np.nanmax(a)) if a.size and np.nanmax(a) > 0 else 1.0
    return {"truth": [lo, hi], "mean": [lo, hi], "variance": [0.0, top(var)], "error": [0.0, top(err)]}


def figure(data: dict) -> go.Figure:
    """The plotly figure at the last image, coloured by the map mean (the page's script updates it)."""
    mesh, frames, records = data["mesh"], data["frames"], data["records"]
    vertices, faces = _vertices(mesh.triangles)
    mapped = mesh.mapped
    last = len(frames["times"]) - 1
    scale = _scales(data)["mean"]
    fig = make_subplots(rows=2, cols=2, column_widths=[0.66, 0.34], horizontal_spacing=0.06, vertical_spacing=0.12,
                        specs=[[{"type": "scene", "rowspan": 2}, {"type": "xy"}], [None, {"type": "xy"}]],
                        subplot_titles=("", "Tr(P) (mapped facets)", "RMSE"))
    x, y, z = vertices.T
    fig.add_trace(go.Mesh3d(x=x, y=y, z=z, i=faces[mapped, 0], j=faces[mapped, 1], k=faces[mapped, 2],
                            intensity=frames["mean"][-1][mapped], intensitymode="cell", colorscale=COLORS["mean"][1],
                            cmin=scale[0], cmax=scale[1], colorbar={"title": {"text": "map mean"}, "x": 0.6,
                                                                    "len": 0.7}, flatshading=True,
                            name="mapped facets", hovertemplate="facet value %{intensity:.4g}<extra></extra>"),
                  row=1, col=1)
    fig.add_trace(go.Mesh3d(x=x, y=y, z=z, i=faces[~mapped, 0], j=faces[~mapped, 1], k=faces[~mapped, 2],
                            color="lightgrey", flatshading=True, name="unmapped facets", hoverinfo="skip"),
                  row=1, col=1)
    tri = mesh.triangles
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    lifted = (tri + SEEN_OFFSET * normals[:, None, :]).reshape(-1, 3)
    seen = frames["seen"][frames["offsets"][last]:frames["offsets"][last + 1]]
    fig.add_trace(go.Mesh3d(x=lifted[:, 0], y=lifted[:, 1], z=lifted[:, 2], i=3 * seen, j=3 * seen + 1,
                            k=3 * seen + 2, color=SEEN_COLOR, opacity=0.7, flatshading=True,
                            name="seen by this image", hoverinfo="skip", showlegend=True), row=1, col=1)
    path = load.broken_lines(data["path"])
    fig.add_trace(go.Scatter3d(x=path["x"], y=path["y"], z=path["z"], mode="lines", name="whole flight",
                               line={"color": "rgb(150,150,150)", "width": 3, "dash": "dash"}, hoverinfo="skip"),
                  row=1, col=1)
    fig.add_trace(go.Scatter3d(x=path["x"], y=path["y"], z=path["z"], mode="lines", name="flown so far",
                               line={"color": "black", "width": 5}, hoverinfo="skip"), row=1, col=1)
    fig.add_trace(go.Scatter3d(x=records["x"], y=records["y"], z=records["z"], mode="markers", name="images",
                               marker={"size": 3, "color": "rgb(214,39,40)"},
                               text=[f"image {k}, t = {t:g} s" for k, t in enumerate(records["t"])],
                               hovertemplate="%{text}<extra></extra>"), row=1, col=1)
    pose = records[["x", "y", "z", "yaw"]].to_numpy()
    cone = frustums(pose[last:], data["camera"])[0]
    fig.add_trace(go.Scatter3d(x=[pose[last, 0]], y=[pose[last, 1]], z=[pose[last, 2]], mode="markers",
                               name="camera", marker={"size": 7, "color": "rgb(255,127,14)", "symbol": "diamond"}),
                  row=1, col=1)
    fig.add_trace(go.Scatter3d(x=cone[:, 0], y=cone[:, 1], z=cone[:, 2], mode="lines", name="view frustum",
                               line={"color": "rgb(255,127,14)", "width": 3}, hoverinfo="skip"), row=1, col=1)
    for row, metric in ((1, "trace"), (2, "rmse")):
        fig.add_trace(go.Scatter(x=records["t"], y=records[metric], mode="lines+markers", line_shape="hv",
                                 name="Tr(P)" if metric == "trace" else "RMSE", showlegend=False,
                                 marker={"size": 4}, line={"color": "rgb(31,119,180)"}), row=row, col=2)
        fig.update_xaxes(title_text="time [s]", row=row, col=2)
    t_last = float(frames["times"][-1])
    for axis in ("x", "x2"):
        fig.add_shape(type="line", x0=t_last, x1=t_last, y0=0, y1=1, xref=axis,
                      yref=f"{'y' if axis == 'x' else 'y2'} domain", line={"color": "rgb(255,127,14)", "width": 2})
    fig.update_layout(height=760, margin={"l": 10, "r": 10, "t": 30, "b": 10}, paper_bgcolor="white",
                      legend={"x": 0.0, "y": 0.0, "orientation": "h", "bgcolor": "rgba(255,255,255,0.6)"},
                      scene={"aspectmode": "data", "xaxis_title": "x [m]", "yaxis_title": "y [m]",
                             "zaxis_title": "z [m]", "camera": {"eye": {"x": 1.5, "y": -1.5, "z": 0.9}}})
    return fig


def _payload(data: dict) -> dict:
    """The arrays the page's script needs, float32 / int32 as base64."""
    frames, mesh, records = data["frames"], data["mesh"], data["records"]
    kept = frames["kept"]
    frame_of = np.searchsorted(kept, np.arange(len(frames["times"])), side="right") - 1  # latest kept ≤ k
    pose = records[["x", "y", "z", "yaw"]].to_numpy()
    path = data["path"]
    return {
        "n_facets": int(len(mesh.facet)), "n_images": int(len(frames["times"])), "n_frames": int(len(kept)),
        "mapped": np.flatnonzero(mesh.mapped).tolist(), "times": frames["times"].tolist(),
        "kept": kept.tolist(), "frame_of": np.maximum(frame_of, 0).tolist(),
        "truth": _b64(data["truth"], np.float32), "mean": _b64(frames["mean"], np.float32),
        "variance": _b64(frames["variance"], np.float32), "seen": _b64(frames["seen"], np.int32),
        "offsets": frames["offsets"].tolist(), "poses": np.round(pose, 4).tolist(),
        "frustums": np.round(frustums(pose, data["camera"]), 4).tolist(),
        "path": np.round(path[["t", "x", "y", "z", "uav"]].to_numpy(), 4).tolist(),
        "image_uav": records["uav"].astype(int).tolist(),
        "scales": _scales(data), "colors": COLORS, "n_seen": np.diff(frames["offsets"]).tolist(),
        "trace": records["trace"].tolist(), "rmse": records["rmse"].tolist(),
    }


SCRIPT = r"""
(function () {
  const D = JSON.parse(document.getElementById('ipp-data').textContent);
  const gd = document.getElementById('ipp-plot');
  const f32 = (s) => new Float32Array(Uint8Array.from(atob(s), (c) => c.charCodeAt(0)).buffer);
  const i32 = (s) => new Int32Array(Uint8Array.from(atob(s), (c) => c.charCodeAt(0)).buffer);
  const truth = f32(D.truth), mean = f32(D.mean), variance = f32(D.variance), seen = i32(D.seen);
  const F = D.n_facets, mapped = D.mapped;
  const slider = document.getElementById('ipp-image'), select = document.getElementById('ipp-color');
  const label = document.getElementById('ipp-label');
  function values(mode, frame) {
    const out = new Array(mapped.length);
    for (let n = 0; n < mapped.length; n++) {
      const f = mapped[n], m = mean[frame * F + f];
      out[n] = mode === 'truth' ? truth[f] : mode === 'mean' ? m : mode === 'variance' ?
        variance[frame * F + f] : Math.abs(m - truth[f]);
    }
    return out;
  }
  function update() {
    const k = Number(slider.value), mode = select.value, frame = D.frame_of[k], t = D.times[k];
    const [lo, hi] = D.scales[mode], [name, scale] = D.colors[mode];
    Plotly.restyle(gd, {intensity: [values(mode, frame)], cmin: [lo], cmax: [hi], colorscale: [scale],
                        'colorbar.title.text': [name]}, [0]);
    const s = Array.from(seen.subarray(D.offsets[k], D.offsets[k + 1]));
    Plotly.restyle(gd, {i: [s.map((f) => 3 * f)], j: [s.map((f) => 3 * f + 1)], k: [s.map((f) => 3 * f + 2)]}, [2]);
    const p = D.poses[k], c = D.frustums[k];
    const flown = [];  // each UAV's path up to t, a null point between UAVs (a gap in the line)
    for (const u of [...new Set(D.path.map((q) => q[4]))]) {
      if (flown.length) flown.push([null, null, null, null]);
      flown.push(...D.path.filter((q) => q[4] === u && q[0] <= t + 1e-9));
      if (u === D.image_uav[k]) flown.push([t, p[0], p[1], p[2]]);
    }
    Plotly.restyle(gd, {x: [flown.map((q) => q[1]), [p[0]], c.map((q) => q[0])],
                        y: [flown.map((q) => q[2]), [p[1]], c.map((q) => q[1])],
                        z: [flown.map((q) => q[3]), [p[2]], c.map((q) => q[2])]}, [4, 6, 7]);
    Plotly.relayout(gd, {'shapes[0].x0': t, 'shapes[0].x1': t, 'shapes[1].x0': t, 'shapes[1].x1': t});
    const held = D.kept[frame] === k ? '' :
      ` (map frame of image ${D.kept[frame]}: records.frames keeps ${D.n_frames})`;
    label.textContent = `image ${k} / ${D.n_images - 1}, t = ${t.toFixed(1)} s, ${D.n_seen[k]} facets seen, ` +
      `Tr(P) = ${D.trace[k].toPrecision(4)}, RMSE = ${D.rmse[k].toPrecision(3)}${held}`;
    gd.dataset.state = `${k}:${mode}`;
  }
  const hash = new URLSearchParams(location.hash.slice(1));
  if (hash.has('image')) slider.value = Math.min(D.n_images - 1, Math.max(0, Number(hash.get('image'))));
  if (hash.has('color') && D.colors[hash.get('color')]) select.value = hash.get('color');
  slider.addEventListener('input', update);
  select.addEventListener('change', update);
  window.ippUpdate = update;
  update();
})();
"""

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:0.5em 1em}} #ipp-bar{{display:flex;gap:1.2em;align-items:center;
flex-wrap:wrap}} #ipp-image{{width:28em}} .meta{{color:#555;font-size:0.85em}}</style>
{head}</head><body>
<h3 style="margin:0.2em 0">{title}</h3>
<div class="meta">{subtitle}</div>
<div id="ipp-bar"><label>colour <select id="ipp-color">{options}</select></label>
<label>image <input id="ipp-image" type="range" min="0" max="{last}" step="1" value="{last}"></label>
<span id="ipp-label"></span></div>
{plot}
<script type="application/json" id="ipp-data">{data}</script>
<script>{script}</script>
</body></html>
"""


def page(data: dict, plotlyjs: bool | str = True) -> str:
    """The viewer's HTML: ``plotlyjs=True`` inlines plotly.js (one self-contained file); ``"directory"`` loads
    ``plotly.min.js`` from the page's folder (the sweep report shares one copy)."""
    records, meta = data["records"], data["meta"]
    r = records.iloc[0]
    title = f"{r['scene']} · {r['field']} · {r['prior']} · {r['planner']} · trial {r['trial']} (seed {r['seed']})"
    frames = data["frames"]
    subtitle = (f"{html.escape(data['stem'])} · {len(frames['times'])} images, {len(frames['kept'])} map frames, "
                f"{len(data['mesh'].facet)} facets · fallbacks {meta.get('fallbacks', 'n/a')} · wall "
                f"{meta.get('wall_s', float('nan')):.1f} s · code {str(meta.get('code_version', '?'))[:10]}")
    plot = figure(data).to_html(full_html=False, include_plotlyjs=plotlyjs, div_id="ipp-plot",
                                config={"displaylogo": False, "responsive": True})
    options = "".join(f'<option value="{k}"{" selected" if k == "mean" else ""}>{v[0]}</option>'
                      for k, v in COLORS.items())
    payload = json.dumps(_payload(data), separators=(",", ":")).replace("</", "<\\/")
    return PAGE.format(title=html.escape(title), subtitle=subtitle, options=options, plot=plot, data=payload,
                       script=SCRIPT, last=len(frames["times"]) - 1, head="")


def write_viewer(results_dir: str | Path, stem: str, out: str | Path, plotlyjs: bool | str = True) -> Path:
    """Write the viewer of trial ``stem`` to ``out`` (atomically); returns the path."""
    out = Path(out)
    write_text(out, page(viewer_data(results_dir, stem), plotlyjs))
    return out


def write_text(path: Path, text: str) -> None:
    """`cli.write_atomic`, then readable by all (a page to open or serve; the temporary is private)."""
    cli.write_atomic(path, text)
    path.chmod(0o644)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = cli.Parser(prog=cli.prog("view"), description=__doc__.splitlines()[0])
    p.add_argument("results_dir", type=Path, help="the sweep's RESULTS_DIR")
    p.add_argument("--stem", help="the trial file's name without .parquet")
    p.add_argument("--planner", help="with --trial: the trial of this planner")
    p.add_argument("--trial", type=int, help="with --planner: the trial index")
    for choice in ("experiment", "scene", "field", "prior"):
        p.add_argument(f"--{choice}", help=f"narrow --planner/--trial to this {choice}")
    p.add_argument("--out", type=Path, required=True, help="the HTML file to write")
    args = p.parse_args(argv)
    if (args.stem is None) == (args.planner is None or args.trial is None):
        p.error("give --stem STEM, or --planner P and --trial I")
    return args


@cli.command
def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: 0 when it wrote the viewer, 2 with one line on bad input."""
    args = parse_args(argv)
    stem = args.stem or find_stem(args.results_dir, args.planner, args.trial, experiment=args.experiment,
                                  scene=args.scene, field=args.field, prior=args.prior)
    out = write_viewer(args.results_dir, stem, args.out)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) for trial {stem}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
