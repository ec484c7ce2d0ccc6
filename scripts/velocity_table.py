#!/usr/bin/env python3
"""The tables of docs/velocity-mode.md from the runs of scripts/velocity_mode.sh.

    python3 scripts/velocity_table.py OUT_DIR [--fast] [--doc docs/velocity-mode.md --section NAME]

One row per run directory under OUT_DIR (its summary keys, from the report's own functions,
without the figures and the shear band).  Default: the runs' table (confining stress, indentation,
peak deviator, membrane-init, wall and CPU time).  ``--fast``: the fast-loading table, one row per
``fast-MODE-vV[-fF]-seedN`` run, with the servo lag Lambda of its config
(:func:`biaxcli.config.velocity_servo_lag`), its nominal inertial number I_0
(:func:`biaxcli.config.nominal_inertial_number`) and the load's mean one, the columns' integral term
at the end of load (in shares of a ball's load) and whether the mean stays within the bound.
``--doc``/``--section``: also write the table into the page, between the lines
``<!-- velocity_table NAME begin -->`` and ``<!-- velocity_table NAME end -->`` (with the command
that made it).
"""

from __future__ import annotations

import argparse
import pathlib
import re
import sys

import numpy as np

from biaxcli import checkpoint as ck
from biaxcli import config as C
from biaxcli.report.summary import indentation, macro
from biaxcli.stages import columns

#: the issue's bound on the mean confinement for loads faster than 2 v_p (docs/velocity-mode.md)
FAST_BOUND = 0.03


def pct(v):
    return "–" if v is None else f"{100 * v:+.2f} %"


def num(v, fmt, unit=""):
    return "–" if v is None else format(v, fmt) + unit


def cpu_seconds(d: pathlib.Path, completed: bool):
    """User + system CPU of the run (velocity_mode.sh's OUT/RUN.cpu, /usr/bin/time's last line;
    a failed command writes its status first); None unless the load completed."""
    try:
        return sum(map(float, (d.parent / f"{d.name}.cpu").read_text().split("\n")[-2].split())) if completed else None
    except (OSError, IndexError, ValueError):
        return None


def stored_config(path: pathlib.Path):
    """The run's config; a run made before ``servo.velocity_limits`` existed (2026-12-17) at a load
    the fast-loading rule now refuses is read as made with the key false, as the script makes it."""
    text = ck.read_config_toml(path)
    try:
        return C.config_from_toml_text(text)
    except C.ConfigError:
        data = C.parse_toml(text)
        data.setdefault("servo", {})["velocity_limits"] = False
        return C.config_from_dict(data)


def runs(out: pathlib.Path):
    for d in sorted(p for p in out.iterdir() if (p / "run.h5").is_file()):
        path = d / "run.h5"
        cfg = stored_config(path)
        rec = ck.read_stages(path)
        hist = ck.read_history(path).get("load", {})
        yield d, path, cfg, rec, hist


def main_table(out: pathlib.Path) -> list[str]:
    lines = ["| run | mean (bias) | largest | applied (mean) | indentation MI mean / max | load mean / max | "
             "peak deviator | MI settled | load wall | CPU |", "|---|---|---|---|---|---|---|---|---|---|"]
    for d, _, cfg, rec, hist in runs(out):
        s = {**macro(hist, cfg.servo.confining_stress), **indentation(cfg, rec)}
        load = rec.get("load", {})
        cpu = cpu_seconds(d, bool(load.get("completed")))
        mi = rec.get("membrane-init", {})
        settled = f"{mi['settled']} ({mi['settle_cycles']:,})" if "settled" in mi else "–"
        emax = s["confining_stress_error_max"]
        dev = s["deviatoric_max"]
        lines.append(
            f"| {d.name} | {pct(s['confining_stress_bias'])} | {num(emax and 100 * emax, '.1f', ' %')} | "
            f"{pct(s['confining_stress_applied_bias'])} | "
            f"{num(s['indentation_membrane_init_mean_rb'], '.2f')} / {num(s['indentation_membrane_init_max_rb'], '.2f')} | "
            f"{num(s['indentation_load_mean_rb'], '.2f')} / {num(s['indentation_load_max_rb'], '.2f')} | "
            f"{num(dev and dev / 1e6, '.3f', ' MPa')} | {settled} | "
            f"{num(load.get('wall_time'), '.0f', ' s')} | {num(cpu, '.0f', ' s')} |")
    return lines


FAST = re.compile(r"fast-(?P<mode>\w+)-v(?P<v>[0-9.]+)(?:-f(?P<f>[0-9.]+))?(?:-b(?P<b>[0-9.]+))?-seed(?P<seed>\d+)$")


def fast_table(out: pathlib.Path) -> list[str]:
    lines = ["| mode | v_p | load's dt factor | beta_b | seed | Lambda | I_0 | I (mean) | mean (bias) | largest | applied (mean) | "
             "integral term at the end, shares | held (mean within 3 %) |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = []
    for d, path, cfg, rec, hist in runs(out):
        m = FAST.match(d.name)
        if m is None or not rec.get("load", {}).get("completed"):
            continue
        s = macro(hist, cfg.servo.confining_stress)
        velocity = cfg.boundary.mode == "velocity"
        lag = C.velocity_servo_lag(C.config_with_overrides(cfg, ['boundary.mode="velocity"', "servo.velocity_limits=false"]))
        bias = "–"
        if velocity:
            _, state, _, _ = ck.load_checkpoint(path, stage="load")
            y = np.asarray(hist["height"])[-1]
            n = int(state["membrane-init.balls_per_column"])
            share = cfg.servo.confining_stress * y / n * cfg.specimen.thickness
            b = [float(state[k]) / share for k in columns.BIAS_KEYS.values() if k in state]
            bias = " / ".join(f"{x:+.2f}" for x in b) if b else "–"
        factor = C.load_timestep_factor(cfg)
        mean = s["confining_stress_bias"]
        held = "–" if mean is None else ("yes" if abs(mean) <= FAST_BOUND else "**no**")
        emax = s["confining_stress_error_max"]
        vp = cfg.loading.platen_velocity
        beta = cfg.boundary.ball_stiffness_factor
        rows.append(((m["mode"], -beta, vp, factor, int(m["seed"])),
                     f"| {m['mode']} | {vp:g} m/s ({vp / 0.05:g} v_p) | {factor:g} | {beta:g} | {m['seed']} | "
                     f"{lag if velocity else float('nan'):.1f} | {C.nominal_inertial_number(cfg):.2g} | "
                     f"{num(s['inertial_number_mean'], '.2g')} | {pct(mean)} | "
                     f"{num(emax and 100 * emax, '.1f', ' %')} | {pct(s['confining_stress_applied_bias'])} | {bias} | "
                     f"{held} |".replace("| nan |", "| – |")))
    lines += [r for _, r in sorted(rows, key=lambda kv: (kv[0][0] != "velocity", kv[0]))]
    return lines


def write_section(doc: pathlib.Path, section: str, lines: list[str], command: str) -> None:
    begin, end = f"<!-- velocity_table {section} begin -->", f"<!-- velocity_table {section} end -->"
    text = doc.read_text()
    if begin not in text or end not in text:
        sys.exit(f"{doc}: no lines {begin} ... {end} to write the table between")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    body = "\n".join([begin, f"Generated by `{command}`:", "", *lines, end])
    doc.write_text(head + body + tail)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=pathlib.Path)
    ap.add_argument("--fast", action="store_true", help="the fast-loading table")
    ap.add_argument("--doc", type=pathlib.Path, help="page to write the table into")
    ap.add_argument("--section", help="the page's section markers (with --doc)")
    ap.add_argument("--command", help="the command to name on the page (default: this one)")
    args = ap.parse_args(argv)
    lines = fast_table(args.out) if args.fast else main_table(args.out)
    print("\n".join(lines))
    if args.doc:
        write_section(args.doc, args.section or ("fast" if args.fast else "table"), lines,
                      args.command or "python3 scripts/velocity_table.py " + " ".join(argv or sys.argv[1:]))


if __name__ == "__main__":
    main()
