"""The sweep report's static scene pictures: per scene one PNG (matplotlib, offscreen: it prints, and needs no
WebGL) of one trial — the mesh with its ground truth, the flown path with its images, and the map mean and
variance at the start / middle / end (:func:`analysis.figures.trial_3d_figure`, the Fig. 5 layout). The trial is
the one :func:`analysis.figures.pick_3d_trials` picks for the scene's first planner in comparison order
(:func:`analysis.arms.order`: ipp when it ran)."""

from __future__ import annotations

import html
import os
import tempfile
from pathlib import Path

import matplotlib
import pandas as pd

from . import arms, figures

DPI = 130  # px per inch of the PNG: 7.16 in → 930 px, sharp on screen and on paper at a page's width


def scene_trials(records: pd.DataFrame) -> pd.DataFrame:
    """One row per scene (trial keys and ``stem``): the pick of its first planner in comparison order."""
    picks = figures.pick_3d_trials(records)  # its trial keys include the stem
    rows = [part.set_index("planner").loc[arms.order(part["planner"], "planner")[0]]
            for _, part in picks.groupby("scene", sort=True)]
    return pd.DataFrame(rows).rename_axis("planner").reset_index()


def write_scene_pictures(results_dir: Path, records: pd.DataFrame, out: Path) -> list[tuple[str, str, str]]:
    """Write ``scene-<scene>.png`` per scene into ``out``; [(scene, file name or "", caption or why not)]."""
    done = []
    for _, r in scene_trials(records).iterrows():
        fig, reason = figures.trial_3d_figure(results_dir, records, r["stem"])
        if fig is None:
            done.append((str(r["scene"]), "", reason))
            continue
        name = f"scene-{figures.slug(str(r['scene']))}.png"
        _save_png(fig, out / name)
        done.append((str(r["scene"]), name, f"trial {r['stem']}"))
    return done


def _save_png(fig, path: Path) -> None:
    """Atomic like every other output: drawn into a temporary file of the same folder, then renamed."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".png")
    os.close(fd)
    try:
        with matplotlib.rc_context(figures.STYLE):
            fig.savefig(tmp, format="png", dpi=DPI)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def scenes_html(pictures: list[tuple[str, str, str]]) -> str:
    """A figure per scene: the PNG and its caption (or the reason it is missing)."""
    if not pictures:
        return "<p>No trial to draw.</p>"
    parts = []
    for scene, name, note in pictures:
        if not name:
            parts.append(f'<p class="warning">{html.escape(scene)}: no picture ({html.escape(note)})</p>')
            continue
        caption = (f"{html.escape(scene)}, {html.escape(note)}. Left: the ground truth (top) and the flown path "
                   "(black) with its images (red) from the start (green) around the mesh (bottom); then the map "
                   "mean (top) and variance (bottom) at the start, middle and end of the mission.")
        parts.append(f'<figure class="scene"><img src="{html.escape(name)}" alt="{html.escape(scene)}: mesh and '
                     f'flown path"><figcaption>{caption}</figcaption></figure>')
    return "\n".join(parts)
