"""Plots of a sweep folder (``sph-sweep --plot DIR``), PNG next to the tables.

- ``phase_diagram.png``: vapour and liquid densities of the two-phase
  members against their mean temperature, mean and standard error across
  seeds (and every member as a small dot), over the Maxwell binodal and the
  spinodal of the fluid (:mod:`vdwsph.thermo`); for slabs also the mass per
  volume of the core and far vapour (members, and seed means with standard
  errors), the coexistence validation's tolerances as bands around the
  binodal, and two panels of the relative deviations from the binodal per
  temperature (:func:`slab_deviations`).
- ``morphology.png``: the liquid shape of each member over (mean density,
  target temperature), seeds side by side, over the binodal and spinodal; the
  shapes the lever rule predicts (:func:`vdwsph.sweep.results.lever_shape`)
  as the background bands.
- ``numerics_<key>.png``: for each numerics axis (h, H, mass, dt,
  integrator, adaptive_dt, ...): the liquid and vapour densities against the
  axis, members as dots (seed scatter), seed means with standard errors.

Densities scaled (562 kg/m^3 in 3D), temperatures scaled (562 K).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from vdwsph.sweep.results import read_json

__all__ = ["plot_sweep", "NUMERICS_KEYS", "slab_deviations", "liquid_tolerance"]

NUMERICS_KEYS = ("numerics.h", "numerics.H", "particles.mass", "numerics.dt",
                 "numerics.integrator", "numerics.adaptive_dt", "numerics.skin",
                 "numerics.cfl", "particles.count", "particles.spacing")
_MARKERS = {"drop": "o", "cylinder": "s", "slab": "D", "vapour cylinder": "P",
            "bubble": "*", "bicontinuous": "X", "liquid": "^", "vapour": "v", "": "."}


def _fluid(out: Path, table: Any):
    from vdwsph.scene import parse_scene

    for key in table["key"]:
        path = out / "members" / key / "scene.toml"
        if path.is_file():
            return parse_scene(path.read_text(encoding="utf-8"), source=str(path)).fluid
    raise ValueError(f"{out}: no member scene to take the fluid from")


def _coexistence(ax, fluid, t_max: float | None = None) -> None:
    from vdwsph import thermo

    tc, rc, _ = thermo.critical_point(fluid)
    T = np.linspace(0.35 * tc, 0.9995 * tc, 200)
    rv, rl, _ = thermo.binodal(fluid, T)
    sv, sl = thermo.spinodal(fluid, T)
    ax.plot(np.concatenate([rv, rl[::-1]]), np.concatenate([T, T[::-1]]), "k-", lw=1.2,
            label="binodal (Maxwell)")
    ax.plot(np.concatenate([sv, sl[::-1]]), np.concatenate([T, T[::-1]]), "k--", lw=0.9,
            label="spinodal")
    ax.plot([rc], [tc], "k+", ms=8)


TOLERANCE_LIQUID = ((0.95, 0.01), (np.inf, 0.02))
"""The coexistence validation's tolerance on the liquid density: 1 % below T = 0.95,
2 % from there (docs/validation.md)."""
TOLERANCE_VAPOUR = 0.20
"""The coexistence validation's tolerance on the vapour density (docs/validation.md)."""


def liquid_tolerance(T: float) -> float:
    """The validation's relative tolerance on the liquid density at temperature ``T``."""
    return next(tol for below, tol in TOLERANCE_LIQUID if T < below)


def _tolerance_bands(ax, fluid, temperatures) -> None:
    """The validation's tolerances around the binodal, over the temperatures shown."""
    from vdwsph import thermo

    tc = thermo.critical_point(fluid)[0]
    lo, hi = float(np.nanmin(temperatures)) - 0.03, float(np.nanmax(temperatures)) + 0.03
    T = np.linspace(max(lo, 0.3 * tc), min(hi, 0.999 * tc), 120)
    rv, rl, _ = thermo.binodal(fluid, T)
    tol = np.array([liquid_tolerance(t) for t in T])
    ax.fill_betweenx(T, rl * (1 - tol), rl * (1 + tol), color="tab:red", alpha=0.15, lw=0,
                     label="validation tolerance (liquid 1 %, 2 % from T = 0.95; vapour 20 %)")
    ax.fill_betweenx(T, rv * (1 - TOLERANCE_VAPOUR), rv * (1 + TOLERANCE_VAPOUR),
                     color="tab:blue", alpha=0.15, lw=0)


def _phase_diagram(out: Path, table: Any, groups: Any, fluid) -> Path | None:
    import matplotlib.pyplot as plt

    ok = table[(table["status"] == "ok") & table.get("two_phase", False).astype(bool)]
    if ok.empty:
        return None
    slabs = "bulk_rho_v" in ok.columns and bool(
        np.isfinite(ok["bulk_rho_v"].astype(float)).any())
    if slabs:
        fig, axes = plt.subplots(1, 3, figsize=(15.0, 4.8),
                                 gridspec_kw={"width_ratios": [1.5, 1, 1]})
        ax = axes[0]
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
    _coexistence(ax, fluid)
    g = groups[groups.get("count", 0) > 0] if not groups.empty else groups
    for col, colour, name in (("rho_v", "tab:blue", "vapour"), ("rho_l", "tab:red", "liquid")):
        ax.plot(ok[col], ok["T_mean"], ".", color=colour, alpha=0.35, ms=4)
        if not g.empty and f"{col}_mean" in g.columns:
            ax.errorbar(g[f"{col}_mean"], g["T_mean_mean"], xerr=g[f"{col}_stderr"],
                        fmt="o", color=colour, ms=5, capsize=3,
                        label=f"{name}: median particle density, mean +- s.e. over seeds")
    if slabs:
        # Mass per volume of the slab's core and far vapour (the coexistence
        # validation's measure): not held up by a particle's own kernel.
        _tolerance_bands(ax, fluid, ok["T_mean"].astype(float))
        for col, colour, name in (("bulk_rho_v", "tab:blue", "vapour"),
                                  ("bulk_rho_l", "tab:red", "liquid")):
            ax.plot(ok[col], ok["T_mean"], "s", mfc="none", color=colour, ms=6, alpha=0.5,
                    label=f"{name}: mass per volume of the slab's core / far vapour")
            if not g.empty and f"{col}_mean" in g.columns:
                ax.errorbar(g[f"{col}_mean"], g["T_mean_mean"], xerr=g[f"{col}_stderr"],
                            fmt="s", color=colour, ms=4, capsize=3)
        _deviation_panels(axes[1], axes[2], ok, fluid)
    ax.set_xlabel("density (scaled, 562 kg/m$^3$)")
    ax.set_ylabel("temperature (scaled, 562 K)")
    ax.set_title("simulated coexistence against the vdW binodal")
    ax.legend(fontsize=7, loc="lower center")
    path = out / "phase_diagram.png"
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def slab_deviations(ok: Any, fluid, liquid: str = "bulk_rho_l",
                    vapour: str = "bulk_rho_v") -> Any:
    """For slab members: the liquid and vapour densities (columns ``liquid`` and
    ``vapour``: by default the mass per volume of the core and far vapour,
    :func:`vdwsph.sweep.results.slab_bulk_densities`) relative to the binodal at
    each member's mean temperature (``dev_l``, ``dev_v``: measured / binodal - 1),
    pooled per target temperature (all members there: both starts, all seeds):
    mean, standard error, count, and whether the mean is within the
    validation's tolerance (:data:`TOLERANCE_LIQUID`, :data:`TOLERANCE_VAPOUR`)."""
    import pandas as pd

    from vdwsph import thermo

    rows = []
    for T, part in ok.groupby("T_target", sort=True):
        rv, rl, _ = thermo.binodal(fluid, part["T_mean"].astype(float).to_numpy())
        dl = part[liquid].astype(float).to_numpy() / rl - 1.0
        dv = part[vapour].astype(float).to_numpy() / rv - 1.0
        row: dict[str, Any] = {"T_target": float(T), "count": len(part)}
        for name, d, tol in (("l", dl, liquid_tolerance(float(T))),
                             ("v", dv, TOLERANCE_VAPOUR)):
            d = d[np.isfinite(d)]
            mean = float(d.mean()) if len(d) else float("nan")
            se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
            row.update({f"dev_{name}": mean, f"dev_{name}_se": se, f"tol_{name}": tol,
                        f"within_{name}": bool(abs(mean) <= tol)})
        rows.append(row)
    return pd.DataFrame(rows)


def _deviation_panels(ax_l, ax_v, ok: Any, fluid) -> None:
    """Relative deviations of the slab fits from the binodal, with the tolerances."""
    from vdwsph import thermo

    pooled = slab_deviations(ok, fluid)
    T_all = ok["T_mean"].astype(float).to_numpy()
    rv, rl, _ = thermo.binodal(fluid, T_all)
    T_span = np.linspace(float(pooled["T_target"].min()) - 0.05,
                         float(pooled["T_target"].max()) + 0.05, 200)
    for ax, col, theory, key, colour, name in (
            (ax_l, "bulk_rho_l", rl, "l", "tab:red", "liquid"),
            (ax_v, "bulk_rho_v", rv, "v", "tab:blue", "vapour")):
        tol = (np.array([liquid_tolerance(t) for t in T_span]) if key == "l"
               else np.full_like(T_span, TOLERANCE_VAPOUR))
        ax.fill_between(T_span, -100 * tol, 100 * tol, color=colour, alpha=0.15, lw=0,
                        label="validation tolerance")
        ax.axhline(0.0, color="k", lw=0.8)
        dev = 100 * (ok[col].astype(float).to_numpy() / theory - 1.0)
        ax.plot(T_all, dev, ".", color=colour, alpha=0.4, ms=5, label="members")
        ax.errorbar(pooled["T_target"], 100 * pooled[f"dev_{key}"],
                    yerr=100 * pooled[f"dev_{key}_se"], fmt="s", color=colour, capsize=3,
                    label="mean +- s.e. per temperature")
        ax.set_xlabel("temperature (scaled)")
        ax.set_ylabel(f"{name}: mass per volume / binodal - 1 (%)")
        ax.set_title(f"{name} density against the binodal", fontsize=10)
        ax.legend(fontsize=7)


def _morphology(out: Path, table: Any, fluid) -> Path | None:
    import matplotlib.pyplot as plt

    from vdwsph import thermo
    from vdwsph.sweep.results import lever_shape

    ok = table[table["status"] == "ok"]
    if ok.empty or "rho_mean" not in ok.columns or ok["rho_mean"].nunique() < 2:
        return None
    fig, ax = plt.subplots(figsize=(8.0, 4.8))
    _coexistence(ax, fluid)
    dim = int(ok["dim"].iloc[0])
    # The lever rule's shape of least area, as coloured bands at each temperature.
    temps = sorted(t for t in ok["T_target"].dropna().unique())
    rho = np.linspace(0.0, float(ok["rho_mean"].max()) * 1.1, 400)
    shades = {"drop": "#dbe9f6", "cylinder": "#c6dbef", "slab": "#9ecae1",
              "vapour cylinder": "#6baed6", "bubble": "#4292c6"}
    for T in temps:
        if T >= thermo.critical_point(fluid)[0]:
            continue
        rv, rl, _ = thermo.binodal(fluid, T)
        kinds = [lever_shape(float(np.clip((r - rv) / (rl - rv), 0, 1)), dim) for r in rho]
        start = 0
        for i in range(1, len(rho) + 1):
            if i == len(rho) or kinds[i] != kinds[start]:
                if kinds[start] in shades:
                    ax.fill_between([rho[start], rho[i - 1]], T - 0.015, T + 0.015,
                                    color=shades[kinds[start]], lw=0)
                    ax.text(0.5 * (rho[start] + rho[i - 1]), T + 0.02, kinds[start],
                            fontsize=6, ha="center")
                start = i
    seen = set()
    for (rho_m, T), part in ok.groupby(["rho_mean", "T_target"], sort=True):
        for j, (_, row) in enumerate(part.iterrows()):
            kind = row.get("shape", "") if isinstance(row.get("shape", ""), str) else ""
            x = rho_m + 0.012 * (j - (len(part) - 1) / 2)
            ax.plot(x, T, _MARKERS.get(kind, "."), color="k", ms=6, mfc="none" if
                    kind in ("drop", "cylinder") else "k",
                    label=kind if kind not in seen else None)
            seen.add(kind)
    ax.set_xlim(0, float(ok["rho_mean"].max()) * 1.1)
    ax.set_xlabel("mean density (scaled)")
    ax.set_ylabel("target temperature (scaled)")
    ax.set_title("liquid shape of each member (bands: lever rule, least interface area)",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    path = out / "morphology.png"
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _numerics(out: Path, table: Any, axes: list[str], seed_key: str) -> list[Path]:
    import matplotlib.pyplot as plt

    paths = []
    ok = table[table["status"] == "ok"]
    for key in axes:
        if key not in NUMERICS_KEYS or key not in ok.columns or ok[key].nunique() < 2:
            continue
        others = [a for a in axes if a not in (key, seed_key) and a in ok.columns]
        fig, axs = plt.subplots(1, 2, figsize=(9, 3.8))
        for (label, part) in (ok.groupby(others, sort=True) if others else [("", ok)]):
            values = sorted(part[key].unique(), key=str)
            xs = {v: i for i, v in enumerate(values)}
            numeric = all(isinstance(v, int | float) and not isinstance(v, bool)
                          for v in values)
            for ax, col in zip(axs, ("rho_l", "rho_v"), strict=True):
                x = part[key].astype(float) if numeric else part[key].map(xs)
                line = ax.plot(x, part[col], ".", alpha=0.5)[0]
                stats = part.groupby(key, sort=True)[col].agg(["mean", "std", "count"])
                se = stats["std"] / np.sqrt(stats["count"])
                gx = stats.index.astype(float) if numeric else [xs[v] for v in stats.index]
                ax.errorbar(gx, stats["mean"], yerr=se, fmt="o-", color=line.get_color(),
                            capsize=3, label=str(label) if others else None)
                if not numeric:
                    ax.set_xticks(range(len(values)), [str(v) for v in values])
                elif min(values) > 0 and max(values) / min(values) > 20:
                    ax.set_xscale("log")
        for ax, name in zip(axs, ("liquid density (median)", "vapour density (median)"),
                            strict=True):
            ax.set_xlabel(key)
            ax.set_ylabel(name)
            if others:
                ax.legend(fontsize=6, title=", ".join(others), title_fontsize=6)
        fig.suptitle(f"results against {key} (dots: members; bars: s.e. over seeds)",
                     fontsize=9)
        fig.tight_layout()
        path = out / f"numerics_{key.replace('.', '_')}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_sweep(out: str | os.PathLike[str]) -> list[Path]:
    """Write the PNG plots of the sweep folder ``out`` (from its results tables;
    they are rebuilt first if missing) and return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import pandas as pd

    from vdwsph.sweep.results import collect, seed_groups

    out = Path(out)
    info = read_json(out / "sweep.json")
    if info is None:
        raise FileNotFoundError(f"{out}: not a sweep folder (no readable sweep.json)")
    if (out / "results.parquet").is_file():
        table = pd.read_parquet(out / "results.parquet")
    else:
        table = collect(out)
    axes, seed_key = list(info.get("axes", [])), info.get("seed_key", "particles.seed")
    groups = seed_groups(table, axes, seed_key)
    fluid = _fluid(out, table)
    paths = [p for p in (_phase_diagram(out, table, groups, fluid),
                         _morphology(out, table, fluid)) if p is not None]
    paths += _numerics(out, table, axes, seed_key)
    return paths
