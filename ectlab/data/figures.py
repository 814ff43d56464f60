"""Figures of the task set and demonstrations (matplotlib, Agg, no timestamps)."""
from __future__ import annotations

import numpy as np

from ..io import demo_names, load_scene, open_demo_file
from ..sim.env import ManipulationEnv
from ..sim.scene import AGENT_CAMERA, WRIST_CAMERA

FIG_RES = 160     # px, re-render resolution for figures (stored obs are the policy's size)


def render_states(scene, states, size: int = FIG_RES, camera: str = AGENT_CAMERA) -> list[np.ndarray]:
    """Re-render stored simulator states of ``scene`` at ``size`` pixels."""
    env = ManipulationEnv(scene, image_size=size, render=True)
    env.reset()
    out = []
    for s in states:
        env.set_state(s)
        out.append(env.render(camera))
    env.close()
    return out


def save_figure(fig, path: str) -> None:
    """Save PNG/PDF without timestamps or software metadata, so reruns are byte-identical."""
    if str(path).endswith(".pdf"):
        fig.savefig(path, metadata={"CreationDate": None, "ModDate": None, "Producer": None, "Creator": None})
    else:
        fig.savefig(path, metadata={"Software": None}, dpi=fig.dpi)


def scenes_figure(paths, out_png: str, frames_per_strip: int = 6) -> None:
    """Agent view of every task's initial scene, then one demo filmstrip per suite."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    initial, strips = [], {}
    for p in paths:
        with open_demo_file(p) as f:
            suite, task = str(f.attrs["suite"]), str(f.attrs["task"])
            grp = f["data"][demo_names(f)[0]]
            scene = load_scene(grp)
            states = grp["states"][()]
            initial.append((suite, task, str(f.attrs["instruction"]), render_states(scene, [states[0]])[0]))
            if suite not in strips:
                idx = np.linspace(0, len(states) - 1, frames_per_strip).round().astype(int)
                strips[suite] = (task, str(f.attrs["instruction"]),
                                 render_states(scene, states[idx]),
                                 render_states(scene, states[idx], camera=WRIST_CAMERA), idx)
    ncol = 5
    nrow_init = int(np.ceil(len(initial) / ncol))
    nrow = nrow_init + 2 * len(strips)
    fig = plt.figure(figsize=(2.2 * max(ncol, frames_per_strip), 2.35 * nrow), dpi=80)
    gs = fig.add_gridspec(nrow, max(ncol, frames_per_strip))
    for i, (suite, task, instr, img) in enumerate(initial):
        ax = fig.add_subplot(gs[i // ncol, i % ncol])
        ax.imshow(img)
        ax.set_title(f"{task}\n{_wrap(instr, 34)}", fontsize=6)
        ax.axis("off")
    for j, (suite, (task, instr, agent, wrist, idx)) in enumerate(strips.items()):
        for k in range(len(agent)):
            for r, imgs in enumerate((agent, wrist)):
                ax = fig.add_subplot(gs[nrow_init + 2 * j + r, k])
                ax.imshow(imgs[k])
                ax.axis("off")
                if r == 0:
                    ax.set_title((f"{task}: {_wrap(instr, 40)}\n" if k == 0 else "\n") + f"step {idx[k]}", fontsize=6)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def _wrap(text: str, width: int) -> str:
    import textwrap
    return "\n".join(textwrap.wrap(text, width))


def conditional_support_figure(summaries, out_png: str, transform: str = "mirror_y") -> None:
    """Each demo's mean lateral action over its first ten steps, originals vs counterparts.

    One panel per suite; x is the task, y the mean of action channel 1 (world y, i.e.
    left-right) over the first ten steps. Blue: original demos; orange: ``transform``
    counterparts (achieved translation).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    suites = []
    for s in summaries:
        if s["suite"] not in suites:
            suites.append(s["suite"])
    fig, axes = plt.subplots(1, len(suites), figsize=(3.2 * len(suites), 3.0), dpi=100, squeeze=False)
    for ax, suite in zip(axes[0], suites):
        rows = [s for s in summaries if s["suite"] == suite]
        for i, s in enumerate(rows):
            jitter = np.linspace(-0.15, 0.15, 7)
            orig = [v for k, v in s["conditional_support"] if k == "original"]
            cp = [v for k, v in s["conditional_support"] if k == transform]
            ax.scatter(i + jitter[np.arange(len(orig)) % 7] - 0.05, orig, s=6, c="tab:blue", alpha=0.6,
                       label="original" if i == 0 else None)
            ax.scatter(i + jitter[np.arange(len(cp)) % 7] + 0.05, cp, s=6, c="tab:orange", alpha=0.6,
                       label=f"{transform} counterpart" if i == 0 else None)
        ax.axhline(0, color="grey", lw=0.5)
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels([s["task"].split("_")[-1] for s in rows], fontsize=7)
        ax.set_title(suite, fontsize=9)
        ax.set_xlabel("task", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("mean lateral action, first 10 steps", fontsize=8)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def counterpart_filmstrip(pairs: list[tuple[str, str]], out_png: str, n_frames: int = 4) -> None:
    """For each (demo file, counterpart file): one original demo beside each of its
    counterparts (one row each), ``n_frames`` frames over the episode."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    blocks = []
    for demo_path, cp_path in pairs:
        with open_demo_file(demo_path) as f, open_demo_file(cp_path) as c:
            cps = [(n, c["data"][n]) for n in demo_names(c)]
            if not cps:
                continue
            src_name = cps[0][1].attrs["source_demo"]
            rows = [("original", f["data"][src_name])] + [(str(g.attrs["transform"]), g) for n, g in cps
                                                          if g.attrs["source_demo"] == src_name]
            block = []
            for label, g in rows:
                st = g["states"][()]
                idx = np.linspace(0, len(st) - 1, n_frames).round().astype(int)
                block.append((label, render_states(load_scene(g), st[idx], size=120), idx))
            blocks.append((str(f.attrs["task"]), str(f.attrs["instruction"]), block))
    nrow = sum(len(b[2]) for b in blocks)
    fig, axes = plt.subplots(nrow, n_frames, figsize=(1.8 * n_frames, 1.9 * nrow), dpi=80, squeeze=False)
    r = 0
    for task, instr, block in blocks:
        for label, imgs, idx in block:
            for k in range(n_frames):
                ax = axes[r][k]
                ax.imshow(imgs[k])
                ax.set_xticks([])
                ax.set_yticks([])
                if k == 0:
                    ax.set_ylabel(f"{task}\n{label}", fontsize=6)
                ax.set_title(f"step {idx[k]}", fontsize=5)
            r += 1
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def training_curves(log_paths, out_png: str, smooth: int = 25) -> None:
    """Per-example flow-matching loss vs update for every model (moving average)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=100)
    colors = {"standard": "tab:blue", "ect_data": "tab:orange", "ect_loss": "tab:green",
              "original_ect_loss": "tab:purple"}
    for p in log_paths:
        parts = str(p).split("/")
        arch, method, scale, seed = parts[-5], parts[-4], parts[-3], parts[-2]
        df = pd.read_csv(p)
        col = "example_loss" if "example_loss" in df else "loss"
        y = df[col].rolling(smooth, min_periods=1).mean()
        ax = axes[0] if arch == "prefix" else axes[1]
        style = "-" if scale == "s100" else (":" if scale == "s25" else "--")
        ax.plot(df["step"], y, style, color=colors.get(method, "k"), lw=0.9,
                label=f"{method} {scale} {seed}")
    for ax, title in zip(axes, ("prefix (pi0.5-like)", "cross (GR00T-like)")):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("update", fontsize=8)
        ax.set_ylabel("per-example flow-matching loss", fontsize=8)
        ax.set_yscale("log")
        ax.tick_params(labelsize=7)
        if ax.lines:
            ax.legend(fontsize=5, ncol=2)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)
