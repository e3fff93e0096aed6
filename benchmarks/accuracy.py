"""Speed against accuracy, with error bars: the bundled ``speed_accuracy`` sweep over seeds.

The paper's quench (1000 particles, mass 0.4, h = 2, H = 4, 0.005 ns hot at
T = 1.5, a 0.3 ns quench to T = 0.5) with one numerical setting changed at a
time -- the fixed time step from 5e-5 to the largest the engine starts
(6.25e-4, below the conductive limit 6.56e-4 of the initial state),
``adaptive_dt`` at the limit and at half of it (``dt_max`` 3e-3, the largest
step stable without the engine's guard), Heun's integrator, the validation's
h = 1.5, H = 3 -- every setting
over the same simulated time and four seeds (a quench is chaotic: one run's
histogram peak is one sample).  The sweep (src/vdwsph/sweeps/speed_accuracy.toml)
runs through :mod:`vdwsph.sweep` on a local cluster of one worker process of one
thread, so that the members' times are not disturbed by each other.

Errors, each with its seed scatter (the standard error of the mean over the
seeds; for a difference of two settings both standard errors in quadrature):

- the liquid density (the peak of the liquid particles' density histogram of
  the last frame) against the binodal liquid density of ``thermo.binodal`` at
  the target temperature;
- the difference of each setting's seed mean from the reference setting's
  (dt = 5e-5): the liquid peak, the liquid median, the vapour median and the
  liquid mass fraction.

A setting is "as accurate" as the reference only when its liquid peak differs
from the reference's by at most that scatter and every one of its members ran
to the end.  Speed: the baseline setting (the paper's fixed dt = 1e-4,
kick-drift-kick) over the setting, by the members' mean wall time and by their
mean CPU time (the CPU time is the robust one on a shared machine).

The sweep folders are kept (a second run skips finished members, resumes
stopped ones) under ``$VDWSPH_ACCURACY_SWEEPS`` (default: a ``vdwsph-accuracy``
folder in the temporary directory); the smoke level runs a two-setting sweep of
a few steps in a temporary folder.  Besides ``accuracy.json`` the benchmark
writes ``accuracy.md`` (its tables, with the machine) and ``accuracy.png``.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.record import Context, Result, Table, markdown_table
from vdwsph.describe import current_name

NAME = "accuracy"
TITLE = "Speed against accuracy, with seed scatter (the speed_accuracy sweep)"
SWEEP = "speed_accuracy"
WORKERS = 1
BASELINE = {"numerics.dt": 1e-4, "numerics.adaptive_dt": False,
            "numerics.integrator": "kick_drift_kick"}
"""The setting speeds are compared with: the paper's fixed step and integrator."""
VERDICT = "rho_l_peak"
"""The result whose difference from the reference decides "as accurate"."""
COMPARED = (("rho_l_peak", "liquid peak"), ("rho_l", "liquid median"),
            ("rho_v", "vapour median"), ("liquid_mass_fraction", "liquid fraction"))

SIZES = {
    "smoke": {"quick": None},
    "quick": {"quick": True},
    "full": {"quick": False},
}


def _smoke_sweep():
    """Two settings of a few steps, two seeds: only the machinery."""
    from vdwsph.sweep import make_sweep

    members = []
    for dt, hot, quench in ((5e-5, 2, 4), (1e-4, 1, 2)):
        members.append({"numerics.integrator": "kick_drift_kick", "numerics.dt": dt,
                        "numerics.adaptive_dt": False, "numerics.cfl": 1.0,
                        "stage.1.steps": hot, "stage.2.steps": quench,
                        "output.frame_every": hot + quench,
                        "output.checkpoint_every": hot + quench})
    return make_sweep("quench", axes={"particles.seed": [1, 2]}, members=members,
                      name="speed_accuracy_smoke", threads=1,
                      reference={"numerics.dt": 5e-5})


def _folder(level: str) -> Path:
    root = os.environ.get("VDWSPH_ACCURACY_SWEEPS")
    base = Path(root) if root else Path(tempfile.gettempdir()) / "vdwsph-accuracy"
    return base / (SWEEP if level == "full" else f"{SWEEP}_{level}")


def _matches(row: Any, values: dict[str, Any]) -> bool:
    for k, v in values.items():
        got = row.get(k)
        if got is None or (isinstance(got, float) and math.isnan(got)):
            return False
        if isinstance(v, float):
            if not math.isclose(float(got), v, rel_tol=1e-12):
                return False
        elif k == "numerics.integrator":  # tables of older runs spell it "verlet"
            if current_name("integrator", str(got)) != v:
                return False
        elif got != v:
            return False
    return True


def _is_set(value: Any) -> bool:
    """Whether a member table gave the key a value (not NaN: a key of other members)."""
    return value is not None and not (isinstance(value, float | np.floating)
                                      and math.isnan(value))


def _is_true(value: Any) -> bool:
    return isinstance(value, bool | np.bool_) and bool(value)


def _label(row: Any) -> str:
    integ = current_name("integrator", str(row.get("numerics.integrator", "kick_drift_kick")))
    name = "Heun" if integ == "heun" else "KDK"
    h, H = row.get("numerics.h"), row.get("numerics.H")
    if _is_set(h):
        name += f", h = {h:g}, H = {H:g}"
    if _is_true(row.get("numerics.adaptive_dt")):
        cfl = row.get("numerics.cfl", 1.0)
        return f"{name}, adaptive dt at {cfl:g} x the limit"
    return f"{name}, fixed dt = {float(row['numerics.dt']):g}"


def _pm(mean: float, se: float, digits: int = 4) -> str:
    if mean is None or not np.isfinite(mean):
        return "-"
    if se is None or not np.isfinite(se):
        return f"{mean:.{digits}g}"
    return f"{mean:.{digits}g} ± {se:.2g}"


def _ratio(a: float, sa: float, b: float, sb: float) -> tuple[float, float]:
    """a / b and its standard error from those of a and b."""
    if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return float("nan"), float("nan")
    r = a / b
    rel = math.hypot(sa / a if np.isfinite(sa) and a else 0.0,
                     sb / b if np.isfinite(sb) and b else 0.0)
    return r, abs(r) * rel


def _members_of(df: Any, group: Any, axes: list[str]) -> Any:
    """The member rows of a seed group (the rows with the group's axis values)."""
    import pandas as pd

    part = df
    for k in axes:
        if k in df.columns and k in group.index:
            value = group[k]
            if not _is_set(value):
                part = part[part[k].isna()]
            else:
                part = part[part[k].map(lambda v, value=value: _is_set(v) and (
                    v == value if not isinstance(v, float | np.floating)
                    else math.isclose(float(v), float(value), rel_tol=1e-12)))]
    return pd.DataFrame(part)


def _first_failure(df: Any, group: Any, axes: list[str]) -> str:
    failed = _members_of(df, group, axes)
    failed = failed[failed["status"] == "failed"]
    if failed.empty:
        return ""
    msg = str(failed.iloc[0]["message"])
    at = msg.find("stopped by")  # the guard's verdict, after its earlier warnings
    msg = msg[at:] if at >= 0 else msg
    return msg[:200] + ("..." if len(msg) > 200 else "")


def _paired(df: Any, group: Any, ref: Any, axes: list[str], seed_key: str,
            col: str) -> tuple[float, float, int]:
    """Mean and standard error of the per-seed differences from the reference (the
    same initial state at both settings), and the number of seeds both ran."""
    mine = _members_of(df, group, axes)
    theirs = _members_of(df, ref, axes)
    mine = mine[mine["status"] == "ok"].set_index(seed_key)[col].astype(float)
    theirs = theirs[theirs["status"] == "ok"].set_index(seed_key)[col].astype(float)
    d = (mine - theirs).dropna().to_numpy()
    if len(d) == 0:
        return float("nan"), float("nan"), 0
    se = float(np.std(d, ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan")
    return float(d.mean()), se, len(d)


def _run_sweep(ctx: Context, cfg: dict):
    from vdwsph.sweep import load_sweep, run_sweep

    if cfg["quick"] is None:
        tmp = tempfile.TemporaryDirectory(prefix="vdwsph-accuracy-smoke-")
        sweep, folder = _smoke_sweep(), Path(tmp.name) / "sweep"
    else:
        tmp = None
        sweep, folder = load_sweep(SWEEP, quick=cfg["quick"]), _folder(ctx.level)
    ctx.log(f"{NAME}: sweep {sweep.name}, {len(sweep.members)} members in {folder} "
            f"({WORKERS} worker of {sweep.threads} thread)")
    run = run_sweep(sweep, folder, workers=WORKERS, progress=None)
    return sweep, folder, run, tmp


def run(ctx: Context) -> Result:
    cfg = ctx.pick(SIZES)
    sweep, folder, sweep_run, tmp = _run_sweep(ctx, cfg)
    try:
        return report(ctx, sweep, folder, sweep_run.table)
    finally:
        if tmp is not None:
            tmp.cleanup()


def report(ctx: Context, sweep: Any, folder: Path, df: Any) -> Result:
    """The result of the sweep ``sweep`` whose member table (``vdwsph.sweep.collect``
    of its folder ``folder``) is ``df``; writes accuracy.md and accuracy.png."""
    from vdwsph import thermo
    from vdwsph.sweep.results import against_reference, seed_groups

    axes = [a for a in sweep.axes if a in df.columns]
    groups = seed_groups(df, axes, sweep.seed_key)
    acc = against_reference(groups, sweep.reference, columns=[c for c, _ in COMPARED])
    fluid = sweep.members[0].scene.fluid
    T = float(groups["T_target"].iloc[0])
    rho_binodal = float(thermo.binodal(fluid, T)[1])
    base = [i for i in range(len(acc)) if _matches(acc.iloc[i], BASELINE)
            and not _is_set(acc.iloc[i].get("numerics.h"))]
    b = acc.iloc[base[0]] if base else acc[acc["reference"]].iloc[0]
    res = Result(NAME, TITLE, parameters={
        "sweep": sweep.name, "sweep_file": sweep.source, "sweep_folder": str(folder),
        "members": len(sweep.members), "seeds": sorted({m.values.get(sweep.seed_key)
                                                        for m in sweep.members}),
        "workers": WORKERS, "threads_per_member": sweep.threads,
        "backend": sweep.backend, "reference": sweep.reference, "baseline": BASELINE,
        "verdict_column": VERDICT, "T_target": T, "binodal_liquid_density": rho_binodal,
    })
    rows = _settings_table(res, acc, df, axes, b, rho_binodal, sweep.seed_key)
    _members_table(res, df, axes)
    _headline(res, rows, rho_binodal, T)
    res.notes += [
        "Every ± is the seed scatter: the standard error of the mean over the seeds; "
        "for a difference from the reference, both standard errors in quadrature. A "
        "setting is 'as accurate' only when its liquid-peak difference from the "
        "reference is within that scatter and all its members ran to the end.",
        "The paired difference is the mean over seeds of (setting - reference) for the "
        "same seed, i.e. the same initial state, with the standard error of those "
        "differences: the shape a seed forms (e.g. a slab instead of a cylinder) moves its "
        "liquid peak at every setting alike, so the paired scatter is the smaller one; it "
        "is shown for information, the verdict uses the unpaired seed scatter.",
        "Speed: the baseline (KDK, fixed dt = 1e-4, the paper's setting) over the "
        "setting, by mean wall time and by mean CPU time of its members (one worker "
        "process of one thread, so members do not compete; the CPU time does not "
        "depend on what else the machine runs, the wall time does).",
        "Fixed steps stop at 6.25e-4: a fixed dt above the conductive limit of the "
        "initial state (6.56e-4) is refused before the sweep runs; a run whose dt "
        "stays above 1.5 x the falling limit for 100 steps is stopped by the engine's "
        "guard (a failed member). Without the guard runs of mass 0.4 stay finite up to "
        "dt = 3.5e-3 (the timestep benchmark); the adaptive runs' dt_max = 3e-3 never "
        "binds.",
    ]
    res.figures.append(_plot(ctx, rows, rho_binodal, T))
    _write_markdown(ctx, res)
    return res


def _settings_table(res: Result, acc: Any, df: Any, axes: list[str], b: Any,
                    rho_binodal: float, seed_key: str) -> list[dict[str, Any]]:
    ref_group = acc[acc["reference"]].iloc[0]
    table = res.table(
        "Settings against the reference (dt = 5e-5) and the binodal; ± = seed scatter",
        ["setting", "seeds ok / failed", "liquid peak", "peak - binodal",
         "peak - reference", "as accurate", "peak - reference, paired by seed",
         "liquid median - reference",
         "vapour - reference", "liquid fraction - reference", "speed (wall)",
         "speed (CPU)", "CPU s per member", "failure"])
    rows = []
    order = sorted(range(len(acc)), key=lambda i: (
        not bool(acc.iloc[i]["reference"]),
        _is_set(acc.iloc[i].get("numerics.h")),
        str(acc.iloc[i].get("numerics.integrator")) == "heun",
        _is_true(acc.iloc[i].get("numerics.adaptive_dt")),
        float(acc.iloc[i]["numerics.dt"]) if "numerics.dt" in acc.columns else 0.0,
        -float(acc.iloc[i].get("numerics.cfl", 1.0) or 1.0)))
    for i in order:
        g = acc.iloc[i]
        r: dict[str, Any] = {"label": _label(g), "reference": bool(g["reference"]),
                             "count": int(g["count"]), "failed": int(g["failed"]),
                             "dt": float(g["numerics.dt"]),
                             "adaptive": _is_true(g.get("numerics.adaptive_dt"))}
        r["peak"], r["peak_se"] = g.get("rho_l_peak_mean", np.nan), g.get("rho_l_peak_stderr",
                                                                           np.nan)
        r["peak_binodal"] = r["peak"] - rho_binodal
        for col, _ in COMPARED:
            r[f"{col}_diff"] = g.get(f"{col}_diff", np.nan)
            r[f"{col}_scatter"] = g.get(f"{col}_scatter", np.nan)
        within = bool(g.get(f"{VERDICT}_as_accurate", False))
        r["as_accurate"] = within and r["failed"] == 0 and r["count"] > 0
        r["speed_wall"], r["speed_wall_se"] = _ratio(b["wall_s_mean"], b["wall_s_stderr"],
                                                     g["wall_s_mean"], g["wall_s_stderr"])
        cpu = "cpu_s_mean" in acc.columns
        r["speed_cpu"], r["speed_cpu_se"] = (
            _ratio(b["cpu_s_mean"], b["cpu_s_stderr"], g["cpu_s_mean"], g["cpu_s_stderr"])
            if cpu else (np.nan, np.nan))
        r["cpu_s"], r["cpu_s_se"] = ((g["cpu_s_mean"], g["cpu_s_stderr"]) if cpu
                                     else (np.nan, np.nan))
        r["failure"] = _first_failure(df, g, axes) if r["failed"] else ""
        r["paired"], r["paired_se"], r["paired_n"] = _paired(df, g, ref_group, axes, seed_key,
                                                             VERDICT)
        rows.append(r)
        verdict = ("reference" if r["reference"] else
                   "yes" if r["as_accurate"] else "no")
        table.add(("reference: " if r["reference"] else "") + r["label"],
                  f"{r['count']} / {r['failed']}", _pm(r["peak"], r["peak_se"]),
                  _pm(r["peak_binodal"], r["peak_se"], 3),
                  "0" if r["reference"] else _pm(r["rho_l_peak_diff"],
                                                 r["rho_l_peak_scatter"], 3),
                  verdict,
                  "0" if r["reference"] else _pm(r["paired"], r["paired_se"], 3),
                  *("0" if r["reference"] else _pm(r[f"{c}_diff"], r[f"{c}_scatter"], 3)
                    for c, _ in COMPARED[1:]),
                  _pm(r["speed_wall"], r["speed_wall_se"], 3),
                  _pm(r["speed_cpu"], r["speed_cpu_se"], 3),
                  _pm(r["cpu_s"], r["cpu_s_se"], 3), r["failure"] or "-")
    return rows


def _members_table(res: Result, df: Any, axes: list[str]) -> Table:
    table = res.table("Every member (last frame)",
                      ["member", "setting", "seed", "status", "steps", "wall s", "CPU s",
                       "liquid peak", "liquid median", "vapour median", "liquid fraction",
                       "shape"])

    def num(row: Any, col: str) -> float | None:
        v = row.get(col)
        try:
            v = float(v)
        except (TypeError, ValueError):
            return None
        return v if math.isfinite(v) else None

    for _, m in df.iterrows():
        table.add(int(m["member"]), _label(m), m.get("particles.seed"), m["status"],
                  m.get("steps"), num(m, "wall_s"), num(m, "cpu_s"), num(m, "rho_l_peak"),
                  num(m, "rho_l"), num(m, "rho_v"), num(m, "liquid_mass_fraction"),
                  m.get("shape") if isinstance(m.get("shape"), str) else None)
    return table


def _headline(res: Result, rows: list[dict[str, Any]], rho_binodal: float, T: float) -> None:
    ref = next(r for r in rows if r["reference"])
    res.headline[f"reference liquid peak (binodal {rho_binodal:.4f} at T = {T:g})"] = _pm(
        ref["peak"], ref["peak_se"])
    good = [r for r in rows if r["as_accurate"] and not r["reference"]]
    key = "speed_cpu" if any(np.isfinite(r["speed_cpu"]) for r in rows) else "speed_wall"
    if good:
        best = max(good, key=lambda r: r[key] if np.isfinite(r[key]) else -1.0)
        res.headline["fastest setting as accurate as the reference"] = (
            f"{best['label']} ({_pm(best[key], best[key + '_se'], 3)} x the baseline's "
            f"speed by {'CPU' if key == 'speed_cpu' else 'wall'} time)")
    else:
        res.headline["fastest setting as accurate as the reference"] = "none"
    res.headline["as accurate"] = ", ".join(r["label"] for r in good) or "none"
    res.headline["not as accurate"] = ", ".join(
        r["label"] for r in rows if not r["as_accurate"] and not r["reference"]
        and r["failed"] == 0) or "none"
    res.headline["stopped by the stability guard (some seeds)"] = ", ".join(
        r["label"] for r in rows if r["failed"]) or "none"


def _write_markdown(ctx: Context, res: Result) -> Path:
    from benchmarks.machine import machine_info

    m = machine_info()
    lines = [f"# {res.title}", "",
             f"Machine: {m.get('cpu_model')}, {m.get('usable_cores')} usable cores, load "
             f"average {m.get('load_average_1min_at_start')} when written; "
             f"{m.get('platform')}; vdwsph {m.get('vdwsph')}; {m.get('date_utc')}.", "",
             f"Sweep `{res.parameters['sweep']}` ({res.parameters['members']} members, seeds "
             f"{res.parameters['seeds']}, {res.parameters['workers']} worker of "
             f"{res.parameters['threads_per_member']} thread, backend "
             f"{res.parameters['backend']}); reference {res.parameters['reference']}, speed "
             f"baseline {res.parameters['baseline']}.", ""]
    lines += [f"- {k}: {v}" for k, v in res.headline.items()] + [""]
    for t in res.tables:
        lines += [f"**{t.title}**", "", markdown_table(t), ""]
    lines += [f"> {n}" + "\n" for n in res.notes]
    lines += [f"![{f}]({f})" for f in res.figures] + [""]
    path = ctx.out / f"{NAME}.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _plot(ctx: Context, rows: list[dict[str, Any]], rho_binodal: float, T: float) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    for i, r in enumerate(rows):
        cost = r["cpu_s"] if np.isfinite(r["cpu_s"]) else np.nan
        color = "k" if r["reference"] else "C2" if r["as_accurate"] else "C3"
        marker = "s" if r["adaptive"] else "^" if "Heun" in r["label"] else "o"
        if np.isfinite(r["peak"]) and np.isfinite(cost):
            a.errorbar(cost, r["peak"], yerr=r["peak_se"] if np.isfinite(r["peak_se"]) else None,
                       fmt=marker, color=color, capsize=3)
            a.annotate(r["label"].replace("KDK, ", ""), (cost, r["peak"]), fontsize=6,
                       xytext=(3, 3), textcoords="offset points")
        d, s = r["rho_l_peak_diff"], r["rho_l_peak_scatter"]
        if not r["reference"] and np.isfinite(d):
            b.errorbar(i, d, yerr=s if np.isfinite(s) else None, fmt=marker, color=color,
                       capsize=3)
    a.axhline(rho_binodal, color="0.4", lw=1, ls="--", label=f"binodal, T = {T:g}")
    a.set_xscale("log")
    a.set_xlabel("CPU time per member, s (mean over seeds)")
    a.set_ylabel("liquid peak density (mean ± seed s.e.)")
    a.legend(fontsize=7)
    a.set_title("answer against cost (green: as accurate as the reference)", fontsize=9)
    b.axhline(0.0, color="k", lw=1)
    b.set_xticks(range(len(rows)))
    b.set_xticklabels([r["label"].replace("KDK, ", "").replace("adaptive dt at", "adapt.")
                       for r in rows], rotation=60, ha="right", fontsize=6)
    b.set_ylabel("liquid peak - reference (± seed scatter)")
    b.set_title("difference from dt = 5e-5 with its seed scatter", fontsize=9)
    fig.tight_layout()
    fig.savefig(ctx.out / f"{NAME}.png", dpi=110)
    plt.close(fig)
    return f"{NAME}.png"
