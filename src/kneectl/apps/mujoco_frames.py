"""Pictures of a MuJoCo run: the last seconds of the walk as a strip of rendered frames, each
labelled with the knee's state then (the TG's cycle fraction, stance or swing, or the safe
state) - ``frames.png``, which the run's ``report.html`` shows.

Rendering needs an OpenGL context: MuJoCo picks it by ``MUJOCO_GL`` (``egl``, ``osmesa`` - the
Debian package ``libosmesa6`` - or ``glfw`` with a display) when it is first imported, so the
frames are rendered in a child process (``python -m kneectl.apps.mujoco_frames SNAPSHOTS PNG``)
with ``MUJOCO_GL`` as the user set it, else ``osmesa`` without a display. Where no context can
be made, :func:`render_strip` returns the reason and the run goes on without pictures.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from kneectl._extras import have, install_hint

FRAMES = 8            # frames in the strip
WIDTH, HEIGHT = 320, 400


def render_strip(snapshots: Path, png: Path, timeout_s: float = 120.0) -> str | None:
    """Render ``snapshots`` into ``png`` in a child process; None on success, else the
    reason there are no pictures (one line)."""
    if not have("matplotlib"):
        return f"no pictures: they need matplotlib ({install_hint('matplotlib')})"
    env = dict(os.environ)
    if "MUJOCO_GL" not in env and not env.get("DISPLAY"):
        env["MUJOCO_GL"] = "osmesa"
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        r = subprocess.run([sys.executable, "-m", "kneectl.apps.mujoco_frames",
                            str(snapshots), str(png)], capture_output=True, text=True,
                           timeout=timeout_s, env=env)
    except subprocess.TimeoutExpired:
        return f"no pictures: rendering took longer than {timeout_s:g} s"
    if r.returncode != 0 or not png.is_file():
        last = [ln for ln in (r.stderr or "").splitlines() if ln.strip()]
        why = last[-1].strip() if last else f"exit {r.returncode}"
        return (f"no pictures: no OpenGL context for MuJoCo (MUJOCO_GL="
                f"{env.get('MUJOCO_GL', '')}; {why[:160]}); on Debian: apt-get install "
                "libosmesa6")
    return None


def _render(snapshots: Path, png: Path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco

    from kneectl.devices.osl_mujoco import build_model, load_mujoco_config

    z = np.load(snapshots)
    cfg = load_mujoco_config()
    mp = str(z["model_path"])
    model = build_model(cfg, Path(mp) if mp else None)
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, HEIGHT, WIDTH)
    try:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = int(model.body("pelvis").id)
        cam.distance, cam.azimuth, cam.elevation = 2.6, 0.0, -8.0
        images = []
        for q in z["qpos"]:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, cam)
            images.append(renderer.render().copy())
    finally:
        renderer.close()
    n = len(images)
    fig, axes = plt.subplots(1, n, figsize=(1.9 * n, 2.9))
    for ax, img, t, lab, col in zip(np.atleast_1d(axes), images, z["t"], z["labels"],
                                    z["colours"], strict=True):
        ax.imshow(img)
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_edgecolor(str(col))
            s.set_linewidth(4)
        ax.set_title(f"{t:.2f} s\n{lab}", fontsize=8, color=str(col))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    png.write_bytes(buf.getvalue())


if __name__ == "__main__":
    _render(Path(sys.argv[1]), Path(sys.argv[2]))
