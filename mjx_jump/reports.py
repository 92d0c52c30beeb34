"""Evaluation reports: JSON + Markdown writers of success and robustness tables, and the source revision."""
from __future__ import annotations

import json
import os

from mjx_jump.protocol import ACCURACY_DEFINITION, DEFAULT_TRIALS

COLUMN_TITLES = {"controller+policy": "Controller + Policy", "controller_only": "Controller Only",
                 "policy_only": "Policy Only", "e2e": "End-to-end"}


def write_report(out_dir: str, stem: str, report: dict, markdown: str) -> str:
    """Write `stem`.json (the report) and `stem`.md (its Markdown) into out_dir; returns the Markdown."""
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, f"{stem}.json"), "w") as f:
        json.dump(report, f, indent=1)
    with open(os.path.join(out_dir, f"{stem}.md"), "w") as f:
        f.write(markdown)
    return markdown


def fmt_stat(s: dict, digits: int = 3) -> str:
    """'mean ± std' of a statistic ({"mean", "std"}), '–' where there were no samples."""
    return "–" if s["mean"] is None else f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def heading(title: str, report: dict, run: str, *setup: str) -> list[str]:
    """The top of a report's Markdown: title, command, `run` (date, device), the policy, `setup` lines."""
    ck = report["checkpoint"]
    return [f"# {title}", "", f"- command: `{report['command']}`", run,
            f"- policy: {ck['directory']} step {ck['step']} (preset {ck['preset']})" if ck else
            "- policy: none (the controller alone)", *setup]


def success_markdown(report: dict) -> str:
    """success.md of a success.json report."""
    cols = report["columns"]
    lines = heading("Jump success rates", report,
                    f"- date: {report['date']}; device: {report['device']}; wall time {report['wall_s']:.1f} s",
                    f"- env preset: {report['preset']}; {report['trials']} trials per task, "
                    f"{report['jumps_per_trial']} consecutive jumps per trial, seed {report['seed']}",
                    f"- {report['success_definition']}")
    lines += ["", "Trial success rate (jump success rate in brackets):", "",
             "| Task | dx (m), dy (m), dyaw (rad) | " + " | ".join(COLUMN_TITLES.get(c, c) for c in cols) + " |",
             "|---|---|" + "---|" * len(cols)]
    for name, t in report["tasks"].items():
        cells = [f"{100 * r['trial_success_rate']:.0f}% ({100 * r['jump_success_rate']:.1f}%)"
                 for r in (report["results"][c][name] for c in cols)]
        lines.append(f"| {name} | {t[0]:g}, {t[1]:g}, {t[2]:.3g} | " + " | ".join(cells) + " |")
    if all("accurate_trial_rate" in r for c in cols for r in report["results"][c].values()):  # older reports lack it
        lines += ["", (f"Accurate trials (accurate jumps; jumps within the position tolerance; jumps within the yaw "
                       f"tolerance). {ACCURACY_DEFINITION}"), "",
                  "| Task | " + " | ".join(COLUMN_TITLES.get(c, c) for c in cols) + " |", "|---|" + "---|" * len(cols)]
        for name in report["tasks"]:
            lines.append(f"| {name} | " + " | ".join(
                f"{100 * r['accurate_trial_rate']:.0f}% ({100 * r['accurate_jump_rate']:.0f}%; "
                f"{100 * r['accurate_position_jump_rate']:.0f}%; {100 * r['accurate_yaw_jump_rate']:.0f}%)"
                for r in (report["results"][c][name] for c in cols)) + " |")
    for c in cols:
        lines += ["", f"## {COLUMN_TITLES.get(c, c)}", "",
                  ("| task | trials | trial success | jump success | landing error (m) | apex (m) | flight time (s) "
                   "| yaw change (rad) | terminations |"), "|---|---|---|---|---|---|---|---|---|"]
        for name, r in report["results"][c].items():
            term = ", ".join(f"{k} {v}" for k, v in r["terminations"].items() if v) or "none"
            lines.append(f"| {name} | {r['trials']} | {100 * r['trial_success_rate']:.1f}% | "
                         f"{100 * r['jump_success_rate']:.1f}% ({r['jumps_succeeded']}/{r['jumps_attempted']}) | "
                         f"{fmt_stat(r['landing_error_m'])} | {fmt_stat(r['apex_height_m'])} | {fmt_stat(r['flight_time_s'])} | "
                         f"{fmt_stat(r['yaw_change_rad'])} | {term} |")
    return "\n".join(lines) + "\n"


def caveats(report: dict) -> list[str]:
    """Why a report is not the acceptance run (device, no policy, too few trials)."""
    notes = []
    if not report["device"].startswith("gpu") and not report["device"].startswith("cuda"):
        notes.append(f"run on {report['device'].split(' ')[0].upper()}, not the GPU")
    if report["checkpoint"] is None:
        notes.append("the controller alone (no trained policy)")
    if report["trials"] < DEFAULT_TRIALS:
        notes.append(f"only {report['trials']} trials per task (the protocol asks for >= {DEFAULT_TRIALS})")
    return notes


def robustness_markdown(report: dict) -> str:
    """robustness.md of a robustness.json report."""
    cols = report["columns"]
    ck = report["checkpoint"]
    conds = report["conditions"]
    tasks = list(report["tasks"])
    notes = caveats(report)
    lines = heading("Robustness to domain randomisation", report,
                    (f"- date: {report['date']}; device: {report['device']}; wall time {report['wall_s']:.1f} s; "
                     f"source {report.get('git') or 'unknown'}"),
                    (f"- env preset: {report['preset']}; tasks {', '.join(tasks)}; {report['trials']} trials per "
                     f"task and condition, {report['jumps_per_trial']} consecutive jumps per trial, seed "
                     f"{report['seed']}"),
                    ("- conditions: each row draws its factors per episode, uniformly in LOW:HIGH (one number on a "
                     "range factor = fixed; mass_scale per link, motor_strength per motor); every other factor "
                     "nominal. latency in s (2 ms steps), noise = Gaussian std per step, push_velocity = largest "
                     "push (m/s, every push_interval s). Trial i starts from the same initial state in every row "
                     "and column."),
                    f"- {report['success_definition']}")
    if notes:
        lines += ["", f"**Interim result: {'; '.join(notes)}.** Not the acceptance run (that needs the trained "
                  f"residual policy, >= {DEFAULT_TRIALS} trials per task, on the GPU)."]
    acc = report["acceptance"]
    lines += ["", "## Acceptance criterion", "", f"Criterion ({acc['criterion']}); judged on the trial success "
              "rate pooled over the tasks, per condition of the acceptance set "
              f"({'; '.join(acc['conditions'])}), and on the worst single task.", ""]
    if acc["missing"]:
        lines.append(f"Not evaluated: conditions missing from this run: {'; '.join(acc['missing'])} "
                     "(add --randomize paper).")
    else:
        for c in cols:
            a = acc["columns"][c]
            meets = "**yes**" if a["pooled_ok"] else "**no**"
            lines.append(f"- {COLUMN_TITLES.get(c, c)}: >= {100 * acc['threshold']:.0f} % in every acceptance "
                         f"condition: {meets} (worst condition {a['worst_condition']}: "
                         f"{100 * a['worst_condition_success_rate']:.1f} %); every task >= "
                         f"{100 * acc['threshold']:.0f} %: {'yes' if a['every_task_ok'] else 'no'} (worst "
                         f"{a['worst_task']} under {a['worst_task_condition']}: "
                         f"{100 * a['worst_task_success_rate']:.1f} %)")
        if ck is None:
            lines.append("- The criterion concerns the trained residual policy: this run has none, so it neither "
                         "meets nor fails it (the controller alone is the baseline).")
        elif notes:
            lines.append(f"- Interim: {'; '.join(notes)}.")
    lines += ["", "## Trial success rate, pooled over tasks (jump success rate in brackets)", "",
              "| Condition | " + " | ".join(COLUMN_TITLES.get(c, c) for c in cols) + " |",
              "|---|" + "---|" * len(cols)]
    for label, cd in conds.items():
        cells = [f"{100 * cd['overall'][c]['trial_success_rate']:.1f}% ({100 * cd['overall'][c]['jump_success_rate']:.1f}%)"
                 for c in cols]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for c in cols:
        lines += ["", f"## {COLUMN_TITLES.get(c, c)}: trial success per task", "",
                  "| Condition | " + " | ".join(tasks) + " | overall | jump success | landing error (m) | terminations |",
                  "|---|" + "---|" * (len(tasks) + 4)]
        for label, cd in conds.items():
            o = cd["overall"][c]
            term = ", ".join(f"{k} {v}" for k, v in o["terminations"].items() if v) or "none"
            err = "–" if o["landing_error_m"] is None else f"{o['landing_error_m']:.3f}"
            lines.append(f"| {label} | " + " | ".join(f"{100 * cd['results'][c][t]['trial_success_rate']:.0f}%"
                                                     for t in tasks)
                         + f" | {100 * o['trial_success_rate']:.1f}% | {100 * o['jump_success_rate']:.1f}% | {err} "
                         f"| {term} |")
    return "\n".join(lines) + "\n"


def git_revision() -> str | None:
    """$MJX_JUMP_REVISION if set (a run from an exported snapshot of a commit, which has no .git of its own and
    would otherwise report whatever repository encloses it); else HEAD of the source tree, '+dirty' with
    uncommitted changes to tracked files under mjx_jump/; None outside git."""
    import subprocess

    if os.environ.get("MJX_JUMP_REVISION"):
        return os.environ["MJX_JUMP_REVISION"]

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "mjx_jump"], cwd=root,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")
