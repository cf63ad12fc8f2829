"""Figures of the finders: Figure 9.12 reproduced, and the spectral radius against the gain."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def figure_9_12(result, path: Path) -> Path:
    """(a) r̂_cb against the true r_cb, (b) the input currents, as Figure 9.12 shows them."""
    cog = result.cog
    t = result.t[:len(result.cog_r_cb)]
    fig, (ax_r, ax_i) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for k, (label, colour) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
        ax_r.plot(t, 1e3 * result.cog_r_cb[:, k], colour, label=rf"$\hat r_{{cb,{label}}}$")
        ax_r.axhline(1e3 * cog["r_cb_true_m"][k], color=colour, ls="--", lw=1,
                     label=rf"true $r_{{cb,{label}}}$")
    ax_r.set_ylabel("mm")
    ax_r.set_title(f"(a) estimated and true vector to the centre of gravity "
                   f"({cog['finder']}, gain {cog['gain']:g})")
    ax_r.legend(ncol=3, fontsize=8)
    ax_r.grid(alpha=0.3)
    for k in range(result.current_applied.shape[1]):
        ax_i.plot(result.t, result.current_applied[:, k], lw=0.8, label=f"$i_{k + 1}$")
    ax_i.set_ylabel("current (A)")
    ax_i.set_xlabel("time (s)")
    ax_i.set_title("(b) input signals")
    ax_i.legend(fontsize=8)
    ax_i.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def convergence_plot(study: dict[str, Any], path: Path) -> Path:
    """Spectral radius of the linearized loop against each finder's gain, with rho = 1."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, entry in study["finders"].items():
        g, rho = np.array(entry["scanned"]).T
        ax.semilogx(g, rho, marker=".", ms=3, label=f"{name} ({entry['gain_unit']})")
        for check in entry["checks"]:
            marker = "o" if check["converged"] else "x"
            ax.plot(check["gain"], 1.0, marker, color="k", ms=5)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_ylim(0.8, 1.2)
    ax.set_xlabel("gain")
    ax.set_ylabel(r"spectral radius $\rho$ (per period)")
    ax.set_title(f"{study['system']}: linearized closed loop (below 1: converges); "
                 "simulated: o converged, x not")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
