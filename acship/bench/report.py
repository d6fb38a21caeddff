"""The benchmark's table rows and targets."""

from __future__ import annotations

from .harness import FUSED_SPEEDUP_TARGETS, SPEEDUP_TARGET, TARGETS

HEADER = (f"{'controller':<10} {'path':<8} {'device':<6} {'dtype':<8} {'B':>6} {'rec':>4} {'episode s':>10} "
          f"{'ship-steps/s':>13} {'x NumPy':>8} {'peak MiB':>9} {'critic':>7} {'actor':>6} {'load':>5} {'thr':>3}  "
          f"{'kernel (path, compiler, threads)':<32} cpu")


def _fmt(row: dict, numpy_rate: float | None) -> str:
    if "error" in row:
        return (f"{row.get('controller', '?'):<10} {row.get('implementation', '-'):<8} {row.get('device', '?'):<6} "
                f"{row.get('dtype', '?'):<8} {row.get('batch', 0):>6}  error: {row['error']}")
    mark = " " if row["complete"] else "~"
    speed = row["ship_steps_per_s"]
    ratio = "" if not numpy_rate or row["controller"] != "actdc" else f"{speed / numpy_rate:.4g}x"
    mem = row.get("cuda_peak_mib", row["peak_rss_mib"])

    def steps(v):
        return "-" if v is None else f"{v:.1f}"
    load = row.get("load_avg_1min_after")
    b = row["batch"] if row["controller"] != "numpy" else f"{row['ships_run']}x1"
    rec = row.get("record_every")
    rec = "-" if rec is None else ("off" if rec >= row["steps"] else str(rec))
    return (f"{row['controller']:<10} {row['implementation'][:8]:<8} {row['device']:<6} {row['dtype']:<8} "
            f"{b:>6} {rec:>4} {mark}{row['episode_s']:>9.2f} {speed:>13.4g} {ratio:>8} {mem:>9.0f} "
            f"{steps(row['mean_critic_steps']):>7} {steps(row['mean_actor_steps']):>6} "
            f"{'' if load is None else f'{load:.1f}':>5} {row.get('threads') or '-':>3}  "
            f"{row.get('kernel', '-'):<32} {row.get('cpu', '-')}")


def _select(rows, key, record_every=1):
    ctrl, impl, dev, dt, b = key
    for r in rows:
        if "error" in r or r.get("record_every") != record_every:
            continue
        if (r["controller"], r["device"], r["dtype"], r["batch"]) == (ctrl, dev, dt, b) and \
                (impl == "-" or r["implementation"] == impl):
            return r
    return None


def targets_report(rows: list[dict]) -> list[dict]:
    """The issue's targets, each met, missed (by what factor) or not measured."""
    out = []
    np_row = next((r for r in rows if r.get("controller") == "numpy" and "error" not in r), None)
    for label, key, limit in TARGETS:
        r = _select(rows, key)
        if r is None:
            out.append({"target": label, "status": "not measured"})
            continue
        v = r["episode_s"]
        out.append({"target": label, "measured_s": v, "status": "met" if v <= limit else "missed",
                    "factor": v / limit, "extrapolated": not r["complete"]})
    for key, need in [SPEEDUP_TARGET, *FUSED_SPEEDUP_TARGETS]:
        r = _select(rows, key)
        path = "" if key[1] == "fast" else f", {key[1]}"
        label = f"AC-TDC, B = {key[4]}, float64, cpu{path}: >= {need:.0f}x the NumPy port's ship-steps/s"
        if r is None or np_row is None:
            out.append({"target": label, "status": "not measured"})
        else:
            ratio = r["ship_steps_per_s"] / np_row["ship_steps_per_s"]
            out.append({"target": label, "measured_ratio": ratio, "status": "met" if ratio >= need else "missed",
                        "factor": need / ratio, "extrapolated": not (r["complete"] and np_row["complete"])})
    return out
