"""Campaign report: ``report.md`` and PNG figures, every number read from ``results.parquet``.

``uav-mj report runs/c1`` (also written at the end of ``uav-mj campaign``). What it shows:

* a ranked table of the compared variants (controller, knowledge mode, reconfiguration …):
  success rate with its Wilson 95 % interval, crashes, errors, median tracking RMSE after the
  fault, recovery, peak tilt, and the observer's detection time, isolation accuracy, false
  alarms and β̂ error when the flights had an observer bank;
* success rate against fault severity, per variant and fault type (``success_vs_severity.png``);
* RMSE box plots before and after the fault, per variant (``rmse_box.png``);
* detection-time distributions per fault kind (``detection_time.png``);
* the isolation confusion matrix, true faulty actuator against the one the bank blamed
  (``isolation_confusion.png``);
* the diagnosis per fault type and severity, per variant (flights with an observer): flights
  whose every fault was isolated, the latest detection time, the largest β̂ error, missed
  detections, "not isolated" alarms, wrong isolations, false alarms (also per flight-hour: the
  severity-0 or fault-free rows are the healthy flights' rate), detected within 1 s, the final
  position error and crashes (:func:`diagnosis_summary`, :func:`diagnosis_table`);
* the crashed and failed flights, with the command that replays each.

A figure whose data is missing (no observer bank → no detection times) is skipped with a note.
Ranking: success rate (higher first), then median RMSE after the fault (lower first).
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from uav_mj.campaign.journal import MANIFEST, _atomic_path, _atomic_write, read_table
from uav_mj.errors import ConfigError
from uav_mj.faults import FAULT_KINDS

_Z95 = 1.959963984540054  # two-sided 95 % normal quantile (Wilson interval)


def _ok(v: Any) -> bool:
    """A usable number (not None, not NaN)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1e-3 and v != 0 else f"{v:.{digits}f}"
    return str(v)


def _median(xs: list[float]) -> float:
    xs = sorted(x for x in xs if _ok(x))
    if not xs:
        return float("nan")
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def _quantile(xs: list[float], q: float) -> float:
    xs = sorted(x for x in xs if _ok(x))
    if not xs:
        return float("nan")
    pos = q * (len(xs) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson 95 % interval of a proportion k/n (well-behaved at 0 and n)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + _Z95**2 / n
    mid = (p + _Z95**2 / (2 * n)) / den
    half = _Z95 * math.sqrt(p * (1 - p) / n + _Z95**2 / (4 * n * n)) / den
    # exact ends: at k = 0 (k = n) the interval starts at 0 (ends at 1), not a rounding away
    return (0.0 if k == 0 else max(0.0, mid - half)), (1.0 if k == n else min(1.0, mid + half))


def _healthy(r: dict[str, Any]) -> bool:
    """A flight whose swept fault is a loss or bias of severity 0: the sweep's healthy
    baseline, with nothing to isolate."""
    return r.get("fault_type") in ("loss", "bias") and r.get("severity") == 0


def _med_max(xs: list[Any], nd: int = 3) -> str:
    """``median / max`` of ``xs``; with missing values (None, NaN: a fault never detected),
    ``median of the rest / missed``."""
    vals = [float(x) if x is not None else math.nan for x in xs]
    if not vals:
        return "—"
    finite = [v for v in vals if not math.isnan(v)]
    if len(finite) < len(vals):
        return f"{_median(finite):.{nd}f} / missed" if finite else "missed"
    return f"{_median(finite):.{nd}f} / {max(finite):.{nd}f}"


def diagnosis_line(key: Any, group: list[dict[str, Any]]) -> dict[str, Any]:
    """The diagnosis figures of a group of flown flights (one severity, one fault case)."""
    hours = sum(float(r.get("duration_s") or 0.0) for r in group) / 3600.0
    fa = sum(int(r.get("false_alarm_count") or 0) for r in group)
    # the flights with a fault that moved the truth (detected, or missed): a healthy flight
    # has no detection time to miss
    faulty = [r for r in group if _ok(r.get("detection_time_max_s"))
              or int(r.get("missed_detection_count") or 0) > 0]
    return {
        "key": key,
        "n": len(group),
        "all_isolated": sum(bool(r.get("faults_all_isolated")) for r in group),
        "detection": _med_max([r.get("detection_time_max_s") for r in faulty]),
        "beta": _med_max([r.get("beta_error_max") for r in faulty]),
        "missed": sum(int(r.get("missed_detection_count") or 0) for r in group),
        "not_isolated": sum(int(r.get("not_isolated_count") or 0) for r in group),
        "wrong": sum(int(r.get("wrong_isolation_count") or 0) for r in group),
        "false_alarms": fa,
        "fa_per_hour": fa / hours if hours > 0 else math.nan,
        "final_err": _med_max([r.get("final_pos_err_m") for r in group]),
        "crashed": sum(r.get("status") == "crashed" for r in group),
        "within_1s": sum(_ok(r.get("detection_time_s")) and r["detection_time_s"] <= 1.0
                         for r in group),
    }


def diagnosis_summary(rows: list[dict[str, Any]], key: Any) -> list[dict[str, Any]]:
    """One :func:`diagnosis_line` per value of ``key`` (a column name, or a function of the
    row) over the flown flights of ``rows``, in the keys' order."""
    groups: dict[Any, list[dict[str, Any]]] = {}
    for r in rows:
        if r.get("status") in ("ok", "crashed"):
            groups.setdefault(r[key] if isinstance(key, str) else key(r), []).append(r)
    return [diagnosis_line(k, groups[k]) for k in sorted(groups, key=lambda x: (str(type(x)), x))]


def diagnosis_table(lines: list[dict[str, Any]], label: str, within_1s: bool = False) -> list[str]:
    """Markdown table of :func:`diagnosis_summary` lines, ``label`` naming the key column;
    ``within_1s`` adds the count of flights whose fault was flagged within 1 s."""
    head = [label, "flights", "all faults isolated", "latest detection, s (median / max)",
            "max |β̂ − β| (median / max)", "missed", "not isolated", "wrong isolation",
            "false alarms", "false alarms / flight-hour", "final pos. error, m (median / max)",
            "crashed"]
    if within_1s:
        head.insert(3, "flagged ≤ 1 s")
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for d in lines:
        fph = f"{d['fa_per_hour']:.1f}" if not math.isnan(d["fa_per_hour"]) else "—"
        cells = [str(d["key"]), str(d["n"]), f"{d['all_isolated']}/{d['n']}", d["detection"],
                 d["beta"], str(d["missed"]), str(d["not_isolated"]), str(d["wrong"]),
                 str(d["false_alarms"]), fph, d["final_err"], str(d["crashed"])]
        if within_1s:
            cells.insert(3, f"{d['within_1s']}/{d['n']}")
        md.append("| " + " | ".join(cells) + " |")
    return md


def _sev_key(v: Any) -> float:
    return float(v) if _ok(v) else math.inf


def _figure(w: float, h: float):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=150, layout="constrained")
    return fig


def _colors(labels: list[str]) -> dict[str, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {lab: cmap(i % 10) for i, lab in enumerate(labels)}


# ---------------------------------------------------------------------------------------------


class _Report:
    def __init__(self, out: Path, rows: list[dict[str, Any]], manifest: dict[str, Any]):
        self.out = out
        self.rows = rows
        self.man = manifest
        self.flown = [r for r in rows if r.get("status") in ("ok", "crashed")]
        self.variants = list(dict.fromkeys(r.get("variant") or "?" for r in rows))
        self.colors = _colors(self.variants)
        self.md: list[str] = []
        self.figures: list[str] = []

    def by_variant(self, rows: list[dict]) -> dict[str, list[dict]]:
        out: dict[str, list[dict]] = defaultdict(list)
        for r in rows:
            out[r.get("variant") or "?"].append(r)
        return out

    # -----------------------------------------------------------------------------------------
    def header(self) -> None:
        m = self.man
        n = len(self.rows)
        total = len(m.get("flights", [])) or n
        st = Counter(r.get("status") for r in self.rows)
        self.md += [
            f"# Campaign report: {m.get('name', self.out.name)}",
            "",
            *([m["description"], ""] if m.get("description") else []),
            f"- campaign file: `{m.get('source', '?')}`, base scenario: `{m.get('base', '?')}`",
            f"- flights: {n} of {total} in the table"
            + (" (**partial**: continue with `--resume`)" if n < total else "")
            + f"; {st.get('ok', 0)} flew, {st.get('crashed', 0)} crashed, "
            f"{st.get('error', 0)} raised an error",
            f"- success: not crashed, final position error ≤ "
            f"{m.get('success', {}).get('max_final_err_m', '?')} m, peak tilt ≤ "
            f"{m.get('success', {}).get('max_tilt_deg', '?')}°",
            f"- swept: {', '.join(f'`{c}`' for c in m.get('axis_columns', [])) or '—'}",
            f"- table: `{self.out / 'results.parquet'}` (one row per flight; every number below "
            "is read from it)",
            "",
        ]

    # -----------------------------------------------------------------------------------------
    def ranking(self) -> None:
        rows = []
        has_obs = any(_ok(r.get("detection_time_s")) or r.get("observer") for r in self.rows)
        for lab, rs in self.by_variant(self.rows).items():
            flown = [r for r in rs if r.get("status") in ("ok", "crashed")]
            k = sum(1 for r in flown if r.get("success"))
            n = len(flown)
            lo, hi = wilson(k, n)
            ok = [r for r in flown if r.get("status") == "ok"]
            rec = [
                r.get("recovery_time_s") for r in ok if r.get("fault_type") not in (None, "none")
            ]
            iso = [  # over the flights with a fault (not the severity-0 baseline)
                r.get("isolation_correct") for r in flown
                if r.get("isolation_correct") is not None and not _healthy(r)
            ]
            rows.append(
                {
                    "variant": lab,
                    "n": len(rs),
                    "flown": n,
                    "success": k / n if n else float("nan"),
                    "ci": (lo, hi),
                    "crashed": sum(1 for r in flown if r.get("status") == "crashed"),
                    "errors": sum(1 for r in rs if r.get("status") == "error"),
                    "rmse_after": _median([r.get("rmse_after_m") for r in ok]),
                    "rmse": _median([r.get("rmse_pos_m") for r in ok]),
                    "recovered": (sum(1 for x in rec if _ok(x)), len(rec)),
                    "recovery": _median(rec),
                    "tilt": _median([r.get("max_tilt_deg") for r in flown]),
                    "detection": _median([r.get("detection_time_s") for r in flown]),
                    "isolation": (sum(bool(x) for x in iso) / len(iso)) if iso else float("nan"),
                    "false_alarms": (
                        sum(
                            r["false_alarm_count"] for r in flown if _ok(r.get("false_alarm_count"))
                        )
                        / max(1, sum(1 for r in flown if _ok(r.get("false_alarm_count"))))
                        if any(_ok(r.get("false_alarm_count")) for r in flown)
                        else float("nan")
                    ),
                    "beta": _median(
                        [abs(r["beta_error"]) for r in flown if _ok(r.get("beta_error"))]
                    ),
                    # a real fault and no alarm at all; an alarm that names no cause
                    "missed": sum(int(r.get("missed_detection_count") or 0) for r in flown),
                    "not_isolated": sum(int(r.get("not_isolated_count") or 0) for r in flown),
                }
            )
        rows.sort(
            key=lambda d: (
                -(d["success"] if _ok(d["success"]) else -1.0),
                d["rmse_after"]
                if _ok(d["rmse_after"])
                else (d["rmse"] if _ok(d["rmse"]) else math.inf),
            )
        )
        self.md += [
            "## Ranking",
            "",
            "Ranked by success rate, then median RMSE after the fault. Medians over the flights "
            "that did not crash (RMSE, recovery) or over every flown flight (tilt, observer).",
            "",
        ]
        head = [
            "rank",
            "variant",
            "flights",
            "success (95 % CI)",
            "crashed",
            "errors",
            "RMSE after fault, m",
            "recovered",
            "recovery, s",
            "peak tilt, °",
        ]
        if has_obs:
            head += ["detection, s", "isolation", "missed", "not isolated",
                     "false alarms / flight", "abs β̂ error"]
        self.md += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for i, d in enumerate(rows, 1):
            ci = d["ci"]
            succ = (
                f"{100 * d['success']:.0f} % ({100 * ci[0]:.0f}–{100 * ci[1]:.0f})"
                if _ok(d["success"])
                else "—"
            )
            rk, rn = d["recovered"]
            cells = [
                str(i),
                f"`{d['variant']}`",
                str(d["n"]),
                succ,
                str(d["crashed"]),
                str(d["errors"]),
                _fmt(d["rmse_after"] if _ok(d["rmse_after"]) else d["rmse"]),
                f"{rk}/{rn}" if rn else "—",
                _fmt(d["recovery"], 2),
                _fmt(d["tilt"], 1),
            ]
            if has_obs:
                cells += [
                    _fmt(d["detection"]),
                    f"{100 * d['isolation']:.0f} %" if _ok(d["isolation"]) else "—",
                    str(d["missed"]),
                    str(d["not_isolated"]),
                    _fmt(d["false_alarms"], 2),
                    _fmt(d["beta"]),
                ]
            self.md.append("| " + " | ".join(cells) + " |")
        if not has_obs:
            self.md += [
                "",
                "_No observer bank in these flights: detection, isolation, false-alarm and β̂ "
                "columns are empty and left out._",
            ]
        self.md.append("")

    # -----------------------------------------------------------------------------------------
    def success_vs_severity(self) -> None:
        self.md += ["## Success rate against fault severity", ""]
        faulty = [r for r in self.flown if r.get("fault_type") not in (None, "none")]
        if not faulty:
            self.md += ["_Skipped: no faulty flights in the table._", ""]
            return
        types = [
            t for t in FAULT_KINDS if any(r["fault_type"] == t for r in faulty)
        ]
        fig = _figure(4.2 * len(types), 3.6)
        axs = fig.subplots(1, len(types), squeeze=False)[0]
        units = {k.name: k.severity_label for k in FAULT_KINDS.values()}
        labels = [v for v in self.variants if any(r.get("variant") == v for r in faulty)]
        for ax, ft in zip(axs, types, strict=True):
            rs = [r for r in faulty if r["fault_type"] == ft]
            sevs = sorted({r.get("severity") for r in rs}, key=_sev_key)
            self.md += [f"**{ft}** (successes / flown flights)", ""]
            self.md += [
                "| variant | " + " | ".join(_fmt(s, 2) for s in sevs) + " |",
                "|---|" + "---:|" * len(sevs),
            ]
            groups = self.by_variant(rs)
            finite = [s for s in sevs if _ok(s)]
            # dodge: variants side by side at each severity, so their intervals do not overlap
            span = (max(finite) - min(finite)) if len(finite) > 1 else 1.0
            step = 0.012 * span if len(finite) > 1 else 0.8 / max(1, len(labels))
            for i, lab in enumerate(labels):
                vr = groups.get(lab, [])
                xs, ys, lo, hi, cells = [], [], [], [], []
                for s in sevs:
                    cell = [r for r in vr if r.get("severity") == s]
                    k = sum(1 for r in cell if r.get("success"))
                    n = len(cell)
                    cells.append(f"{k}/{n}" if n else "—")
                    if n and _ok(s):
                        a, b = wilson(k, n)
                        xs.append(s + (i - (len(labels) - 1) / 2) * step)
                        ys.append(k / n)
                        lo.append(k / n - a)
                        hi.append(b - k / n)
                if vr:
                    self.md.append(f"| `{lab}` | " + " | ".join(cells) + " |")
                if not xs:
                    continue
                style = {"color": self.colors[lab], "label": lab, "capsize": 3}
                if len(finite) > 1:
                    ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", ms=4, lw=1.4, **style)
                else:  # one severity (failures): a bar per variant
                    ax.bar([i], ys, yerr=[lo, hi], width=0.7, alpha=0.8, **style)
            self.md.append("")
            if len(finite) > 1:
                ax.set_xticks(finite, [_fmt(s, 2) for s in finite], fontsize=7)
                ax.set_xlabel(units[ft])
            else:
                ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
                ax.set_xlabel(f"variant ({ft}, severity {_fmt(finite[0], 2) if finite else '—'})")
            ax.set_title(f"{ft} faults")
            ax.set_ylabel("success rate")
            ax.set_ylim(-0.03, 1.05)
            ax.grid(alpha=0.3, axis="y")
        handles, names = axs[0].get_legend_handles_labels()
        if len(labels) > 1 and handles:
            fig.legend(
                handles, names, loc="outside lower center", ncols=min(5, len(names)), fontsize=7
            )
        self.save(fig, "success_vs_severity.png", "Success rate (Wilson 95 % interval) vs severity")

    # -----------------------------------------------------------------------------------------
    def rmse_boxes(self) -> None:
        self.md += ["## Tracking error", ""]
        ok = [r for r in self.rows if r.get("status") == "ok"]
        faulty = any(_ok(r.get("rmse_after_m")) for r in ok)
        cols = (
            [("rmse_before_m", "before the fault"), ("rmse_after_m", "after the fault")]
            if faulty
            else [("rmse_pos_m", "whole flight")]
        )
        groups = self.by_variant(ok)
        labels = [v for v in self.variants if v in groups]
        if not labels:
            self.md += ["_Skipped: no flight finished without crashing._", ""]
            return
        fig = _figure(max(4.5, 1.1 * len(labels) + 2) * len(cols) / 1.4, 3.6)
        axs = fig.subplots(1, len(cols), squeeze=False)[0]
        for ax, (col, title) in zip(axs, cols, strict=True):
            data = [[r[col] for r in groups[lab] if _ok(r.get(col))] for lab in labels]
            keep = [(lab, d) for lab, d in zip(labels, data, strict=True) if d]
            if not keep:
                ax.set_axis_off()
                continue
            bp = ax.boxplot(
                [d for _, d in keep],
                tick_labels=[lab for lab, _ in keep],
                patch_artist=True,
                showfliers=True,
                flierprops={"ms": 3},
            )
            for patch, (lab, _) in zip(bp["boxes"], keep, strict=True):
                patch.set_facecolor(self.colors[lab])
                patch.set_alpha(0.55)
            vals = [x for _, d in keep for x in d if x > 0]
            if vals and max(vals) / min(vals) > 30:
                ax.set_yscale("log")
            ax.set_title(f"position RMSE {title}")
            ax.set_ylabel("RMSE, m")
            ax.tick_params(axis="x", labelrotation=30, labelsize=7)
            ax.grid(alpha=0.3, axis="y")
        n_crash = sum(1 for r in self.rows if r.get("status") == "crashed")
        self.save(
            fig,
            "rmse_box.png",
            "Position RMSE per variant (flights that did not crash"
            + (f"; {n_crash} crashed flight{'s' * (n_crash != 1)} left out" if n_crash else "")
            + ")",
        )
        col = cols[-1][0]
        self.md += [
            f"| variant | flights | median `{col}` | p10 | p90 |",
            "|---|---:|---:|---:|---:|",
        ]
        for lab in labels:
            xs = [r.get(col) for r in groups[lab]]
            self.md.append(
                f"| `{lab}` | {len(groups[lab])} | {_fmt(_median(xs))} | "
                f"{_fmt(_quantile(xs, 0.1))} | {_fmt(_quantile(xs, 0.9))} |"
            )
        self.md.append("")

    # -----------------------------------------------------------------------------------------
    def detection(self) -> None:
        self.md += ["## Fault detection time", ""]
        rs = [
            r
            for r in self.flown
            if r.get("fault_type") not in (None, "none") and _ok(r.get("detection_time_s"))
        ]
        if not rs:
            self.md += [
                "_Skipped: no detection times in the table (the flights had no observer bank, "
                "`[observer] enabled = true`)._",
                "",
            ]
            return

        def kind(r: dict) -> str:
            ft = r["fault_type"]
            return ft if ft == "failure" else f"{ft}/{r.get('fault_profile') or 'step'}"

        kinds = sorted({kind(r) for r in rs})
        data = [[r["detection_time_s"] for r in rs if kind(r) == k] for k in kinds]
        fig = _figure(max(4.0, 1.3 * len(kinds) + 2), 3.4)
        ax = fig.subplots()
        ax.boxplot(data, tick_labels=kinds, showfliers=True, flierprops={"ms": 3})
        for i, d in enumerate(data, 1):
            ax.plot([i] * len(d), d, ".", alpha=0.35, ms=3, color="tab:blue")
        ax.set_ylabel("detection time after onset, s")
        ax.set_title("detection time per fault kind")
        ax.grid(alpha=0.3, axis="y")
        self.save(fig, "detection_time.png", "Detection time per fault kind")
        with_obs = [
            r for r in self.flown if r.get("fault_type") not in (None, "none") and r.get("observer")
        ]
        self.md += [
            "| fault kind | detected | median, s | p90, s | max, s |",
            "|---|---:|---:|---:|---:|",
        ]
        for k, d in zip(kinds, data, strict=True):
            n_obs = sum(1 for r in with_obs if kind(r) == k) or len(d)
            self.md.append(
                f"| {k} | {len(d)}/{n_obs} | {_fmt(_median(d))} | {_fmt(_quantile(d, 0.9))} | "
                f"{_fmt(max(d))} |"
            )
        self.md.append("")

    # -----------------------------------------------------------------------------------------
    def isolation(self) -> None:
        self.md += ["## Fault isolation", ""]
        rs = [
            r
            for r in self.flown
            if r.get("fault_actuator") and r.get("isolated_actuator") is not None
        ]
        # a loss or bias of severity 0 is a healthy flight (the sweeps' baseline): nothing to
        # isolate; its alarms are the false alarms of "Diagnosis per severity"
        healthy = [r for r in rs if _healthy(r)]
        rs = [r for r in rs if not _healthy(r)]
        if healthy:
            self.md += [f"_{len(healthy)} flights whose fault has severity 0 (healthy) are left "
                        "out here._", ""]
        if not rs:
            self.md += [
                "_Skipped: no isolation results in the table (the flights had no observer bank)._",
                "",
            ]
            return
        truth = sorted({r["fault_actuator"] for r in rs})
        blamed = sorted({r["isolated_actuator"] for r in rs} - {"none"})
        cols = [*sorted(set(truth) | set(blamed)), "none"]
        counts = Counter((r["fault_actuator"], r["isolated_actuator"]) for r in rs)
        fig = _figure(0.55 * len(cols) + 2.2, 0.5 * len(truth) + 1.8)
        ax = fig.subplots()
        import numpy as np

        mat = np.array([[counts.get((t, c), 0) for c in cols] for t in truth], dtype=float)
        norm = mat / np.maximum(mat.sum(axis=1, keepdims=True), 1)
        im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
        for i in range(len(truth)):
            for j in range(len(cols)):
                if mat[i, j]:
                    ax.text(
                        j,
                        i,
                        f"{int(mat[i, j])}",
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="white" if norm[i, j] > 0.6 else "black",
                    )
        ax.set_xticks(range(len(cols)), cols, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(truth)), truth, fontsize=7)
        ax.set_xlabel("isolated by the observer bank")
        ax.set_ylabel("true faulty actuator")
        fig.colorbar(im, ax=ax, label="fraction of row", shrink=0.8)
        self.save(
            fig, "isolation_confusion.png", "Isolation confusion matrix (counts; colour: row)"
        )
        self.md += [
            "| true \\ isolated | " + " | ".join(cols) + " |",
            "|---|" + "---:|" * len(cols),
        ]
        for t in truth:
            self.md.append(
                f"| {t} | " + " | ".join(str(counts.get((t, c), 0)) for c in cols) + " |"
            )
        classes = Counter(
            (r["fault_type"], r.get("diagnosed_class")) for r in rs if r.get("diagnosed_class")
        )
        if classes:
            self.md += ["", "| true fault type | diagnosed class | flights |", "|---|---|---:|"]
            for (ft, cls), k in sorted(classes.items()):
                self.md.append(f"| {ft} | {cls} | {k} |")
        self.md.append("")

    # -----------------------------------------------------------------------------------------
    def diagnosis(self) -> None:
        """Per variant, fault type and severity: :func:`diagnosis_table` (observer flights)."""
        rs = [r for r in self.flown if r.get("observer")]
        if not rs:
            return  # the ranking already says there was no observer
        self.md += [
            "## Diagnosis per severity",
            "",
            "Flights with an observer, per variant, fault type and severity (severity 0 or no "
            "fault: the healthy flights, whose false alarms per flight-hour is the false-alarm "
            "rate). A flight's faults are all isolated when each faulty rotor is diagnosed with "
            "its own fault; detection is that of the flight's last-detected fault; *missed*: a "
            "fault with no alarm at all; *not isolated*: an alarm that names no cause; *wrong "
            "isolation*: a fault put on another rotor; *false alarms*: alarms on rotors without "
            "a fault. Flagged ≤ 1 s: the campaign's fault (its `fault_index`) detected within 1 s.",
            "",
        ]
        order = {k: i for i, k in enumerate(FAULT_KINDS)}

        def case(r: dict[str, Any]) -> tuple[int, float, str]:
            ft = r.get("fault_type") or "none"
            sev = r.get("severity")
            sev = float(sev) if _ok(sev) else 0.0
            return (order.get(ft, len(order)), sev, ft)

        for lab, vr in self.by_variant(rs).items():
            lines = diagnosis_summary(vr, case)
            for d in lines:
                _, sev, ft = d["key"]
                d["key"] = ("none" if ft == "none" else f"{ft} {sev:+.2f}" if ft == "bias"
                            else f"{ft} {_fmt(sev, 2)}")
            self.md += [f"**`{lab}`**", "", *diagnosis_table(lines, "fault, severity",
                                                             within_1s=True), ""]

    def failures(self) -> None:
        crashed = [r for r in self.rows if r.get("status") == "crashed"]
        errors = [r for r in self.rows if r.get("status") == "error"]
        self.md += ["## Crashed and failed flights", ""]
        if not crashed and not errors:
            self.md += ["None.", ""]
            return
        if crashed:
            self.md += [
                f"{len(crashed)} flights crashed (by variant: "
                + ", ".join(
                    f"`{k}` {v}" for k, v in Counter(r.get("variant") for r in crashed).items()
                )
                + ").",
                "",
                "| flight | variant | fault | severity | reason |",
                "|---|---|---|---:|---|",
            ]
            for r in crashed[:30]:
                self.md.append(
                    f"| `{r['flight_id']}` | `{r.get('variant')}` | {r.get('fault_type')} "
                    f"{r.get('fault_actuator') or ''} | {_fmt(r.get('severity'), 2)} | "
                    f"{r.get('crash_reason') or '—'} |"
                )
            if len(crashed) > 30:
                self.md.append(f"| … | {len(crashed) - 30} more | | | |")
            self.md.append("")
        if errors:
            self.md += [
                f"{len(errors)} flights raised an error (traceback in "
                "`flights/<id>/error.txt`; `--resume` flies them again):",
                "",
            ]
            for r in errors[:30]:
                self.md.append(f"- `{r['flight_id']}`: {r.get('error')}")
            self.md.append("")
        first = (crashed or errors)[0]["flight_id"]
        self.md += [
            f"Replay any flight: `uav-mj fly {self.out / 'flights' / first / 'scenario.toml'}`",
            "",
        ]

    # -----------------------------------------------------------------------------------------
    def save(self, fig: Any, name: str, caption: str) -> None:
        # written beside and renamed: a crash never leaves a half figure (the temporary name
        # ends in .tmp, so matplotlib is told the format)
        with _atomic_path(self.out / name) as tmp:
            fig.savefig(tmp, format=Path(name).suffix.lstrip(".") or "png")
        self.figures.append(name)
        self.md += [f"![{caption}]({name})", "", f"_{caption}._", ""]

    def write(self) -> Path:
        if not self.rows:
            self.md += [
                f"# Campaign report: {self.man.get('name', self.out.name)}",
                "",
                "No flights.",
            ]
        else:
            self.header()
            self.ranking()
            self.success_vs_severity()
            self.rmse_boxes()
            self.detection()
            self.isolation()
            self.diagnosis()
            self.failures()
        path = self.out / "report.md"
        _atomic_write(path, "\n".join(self.md).rstrip() + "\n")  # whole or the previous one
        return path


def write_report(campaign_dir: str | Path) -> Path:
    """Write ``report.md`` and its figures into ``campaign_dir``; returns the markdown path."""
    out = Path(campaign_dir)
    if not out.is_dir():
        raise ConfigError(f"campaign folder not found: {out}")
    rows = read_table(out)
    man_path = out / MANIFEST
    manifest = json.loads(man_path.read_text()) if man_path.exists() else {}
    return _Report(out, rows, manifest).write()


def main_report(args: Any) -> int:
    """``uav-mj report DIR``."""
    path = write_report(args.campaign_dir)
    print(f"wrote {path}")
    return 0
