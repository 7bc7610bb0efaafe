"""PNG figures of an evaluation (matplotlib, Agg backend, no display needed).

Per trajectory and tracking mode the thesis' four error-vs-time figures — J† error (Figures 6-3, 6-11,
6-20), joint-velocity error (6-4, 6-12, 6-21), Cartesian-velocity error (6-5, 6-13, 6-22), Cartesian
error (6-6, 6-14, 6-23) — each as every element over time plus its 2-norm, and per trajectory the
commanded path beside the tracked ones (Figure 6-1, 6-15).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402

from ..fileio import atomic_output  # noqa: E402

_METADATA = {"Software": None}      # no version string in the PNG: same inputs, same bytes
MAX_POINTS = 800
"""Samples drawn per line in the error-vs-time figures (longer series are strided)."""

ERROR_FIGURES = {
    "pinv_err": ("J† error  J†_DLS − J†_model", "J†[{r},{c}]", ""),
    "qdot_err": ("joint-velocity error  (J†_DLS − J†_model)·ẋ", "joint {i}", "rad/s"),
    "vel_err": ("Cartesian-velocity error  J·θ̇ − ẋ_d", "{row}", "{unit}/s"),
    "pos_err": ("Cartesian-position error  FK(θ) − x_d", "{row}", "{unit}"),
}


def save(fig, path: Path) -> Path:
    """Write ``fig`` as PNG atomically and close it."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata=_METADATA)
    plt.close(fig)
    return path


def error_figures(t: np.ndarray, curves: dict[str, np.ndarray], *, dof: int, task: tuple[str, ...],
                  unit: str, title: str, out_dir: Path, stem: str) -> list[Path]:
    """The four error figures for one tracked path; curves as from ``metrics.error_curves``.

    Each figure: top, every element vs time; bottom, the per-step 2-norm. The position figure adds the
    orientation angle and the velocity figure the angular rows when the task has them.
    """
    lin = [r for r in task if r in ("x", "y", "z")]
    ang = [r for r in task if r not in lin]
    # Draw at most ~MAX_POINTS samples per line: a 200 Hz Titan path has 4,000 steps and 36
    # J† elements, and drawing every point made plotting most of an evaluation's run time.
    # Maxima are in metrics.json; these figures show the shape over time.
    stride = max(1, -(-len(t) // MAX_POINTS))
    t = t[::stride]
    paths = []
    for key, (what, label, yunit) in ERROR_FIGURES.items():
        values = curves[key][::stride]
        extra = {"vel_err": "ang_vel_err", "pos_err": "ori_err"}.get(key)
        extra = extra if extra in curves else None
        fig, axes = plt.subplots(3 if extra else 2, 1, figsize=(8, 7.5 if extra else 6), sharex=True)
        for j in range(values.shape[1]):
            if key == "pinv_err":
                name = label.format(r=j // len(task) + 1, c=j % len(task) + 1)
            elif key == "qdot_err":
                name = label.format(i=j + 1)
            else:
                name = lin[j]
            axes[0].plot(t, values[:, j], lw=0.8, label=name)
        axes[0].set_ylabel(yunit.format(unit=unit) or "element")
        if values.shape[1] <= 12:
            axes[0].legend(fontsize=7, ncol=min(values.shape[1], 6), loc="upper right")
        axes[1].plot(t, np.linalg.norm(values, axis=1), color="k", lw=1.0)
        axes[1].set_ylabel("2-norm")
        if extra:
            data = curves[extra][::stride]
            if data.ndim == 1:
                axes[2].plot(t, data, color="tab:red", lw=1.0, label="orientation angle")
                axes[2].set_ylabel("rad")
            else:
                for j in range(data.shape[1]):
                    axes[2].plot(t, data[:, j], lw=0.8, label=ang[j])
                axes[2].set_ylabel("rad/s")
            axes[2].legend(fontsize=7, loc="upper right")
        axes[-1].set_xlabel("time (s)")
        axes[0].set_title(f"{title}: {what}", fontsize=10)
        for ax in axes:
            ax.grid(True, alpha=0.3)
        fig.subplots_adjust(left=0.11, right=0.97, top=0.94, bottom=0.08, hspace=0.12)  # tight_layout is slow
        paths.append(save(fig, Path(out_dir) / f"{stem}_{key}.png"))
    return paths


def path_figure(commanded: np.ndarray, tracked: dict[str, np.ndarray], *, task: tuple[str, ...], unit: str,
                title: str, path: Path) -> Path:
    """Commanded vs tracked end-effector path: x-y plane for a 2-D task, 3-D axes otherwise.

    commanded ``(K, n_lin)`` and each tracked ``(K, n_lin)`` position array (label → positions).
    """
    lin = [r for r in task if r in ("x", "y", "z")]
    three_d = len(lin) >= 3
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d") if three_d else fig.add_subplot()
    ax.plot(*commanded.T[:3], color="k", lw=2.0, alpha=0.5, label="commanded")
    for (label, pos), style in zip(tracked.items(), ("-", "--", ":", "-.")):
        ax.plot(*pos.T[:3], ls=style, lw=1.0, label=label)
    ax.set_xlabel(f"{lin[0]} ({unit})")
    ax.set_ylabel(f"{lin[1]} ({unit})" if len(lin) > 1 else "")
    if three_d:
        ax.set_zlabel(f"{lin[2]} ({unit})")
    else:
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def family_comparison(rows: list[dict], path: Path) -> Path:
    """Bar chart (log scale) of the largest Cartesian-position error per family.

    rows: dicts with ``label`` (e.g. "planar3r circle"), ``family``, ``open`` and ``closed`` values
    (None when missing); one panel per label.
    """
    labels = sorted({r["label"] for r in rows})
    fig, axes = plt.subplots(1, len(labels), figsize=(max(4.0, 3.2 * len(labels)), 4), squeeze=False)
    for ax, label in zip(axes[0], labels):
        sub = [r for r in rows if r["label"] == label]
        x = np.arange(len(sub))
        for offset, mode, color in ((-0.2, "open", "tab:blue"), (0.2, "closed", "tab:orange")):
            vals = [np.nan if r[mode] is None else r[mode] for r in sub]
            ax.bar(x + offset, vals, width=0.4, color=color, label=f"{mode} loop")
        ax.set_xticks(x, [r["family"] for r in sub], rotation=30, fontsize=8)
        ax.set_yscale("log")
        ax.set_title(f"{label}\nmax position error ({sub[0]['unit']})", fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def physics_loop_errors(panels: list[dict], path: Path) -> Path:
    """TCP error over time in the physics loop (``ikpipe sim``), one panel per robot and path: each
    panel's ``curves`` map a predictor (a family, or ``dls``) to its error ``(K,)`` at times ``t (K,)``;
    ``label`` and ``unit`` name the panel and its axis."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.4 * len(panels) + 0.6), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels):
        stride = max(1, -(-len(panel["t"]) // MAX_POINTS))
        for name, error in panel["curves"].items():
            ax.plot(panel["t"][::stride], error[::stride], lw=1.0 if name == "dls" else 0.8,
                    color="k" if name == "dls" else None, label=name)
        ax.set_title(panel["label"], fontsize=9)
        ax.set_ylabel(f"TCP error ({panel['unit']})")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    return save(fig, path)
