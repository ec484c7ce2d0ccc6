"""The shear-band ensemble study: `biax sweep` over `generate.seed` for each variant, the
ensemble statistics of each (biaxcli.report.ensemble), and the page docs/shear-bands.md.

    python3 scripts/band_study.py [--fast] [--out DIR] [--variants none,centre] [--seeds N]
                                  [--workers N] [--doc PATH] [--specs-only]

(scripts/band_study.sh is the same with this tree on PYTHONPATH.)  Rerunning the same command
resumes: the sweeps skip finished runs.  Variants (VARIANTS):

* ``none``: no imperfection;
* ``centre``: a weak zone (friction x ZONE_FRICTION, ZONE_RADIUS mean diameters) at the centre;
* ``seeded``: the same weak zone at a point drawn from the seed by :func:`seeded_position`;
* ``large``: no imperfection, the specimen with twice the disks (configs/shear-band.toml itself);
* ``ordered``: no imperfection, the disks numbered cell by cell (``generate.spatial_order``): the
  same specimens in another memory order, so another rounding and another trajectory.  Its
  distribution against ``none``'s says whether that renumbering changes the answer.

Every variant sets ``generate.spatial_order`` explicitly, so that its runs stay the planned
config (and are skipped on a rerun) whatever that key's default.

No rule looks at any run's result.  The specimen (SPECIMENS): ``study`` is configs/shear-band.toml
with width and height scaled by 1/sqrt(2) (about 5,200 disks instead of 10,400, the same grains
and the same strain rate); ``--fast`` uses configs/quick.toml with rolling resistance (about
120 disks, seconds a run: it tests the machinery, its bands are not clean).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from biaxcli import sweep as S  # noqa: E402
from biaxcli.report import ensemble as E  # noqa: E402
from biaxcli.report import band as B  # noqa: E402
from biaxcli.study import fill, read_template  # noqa: E402

TEMPLATE = ROOT / "biaxcli" / "templates" / "shear-bands.md.in"
SCALE = 1.0 / math.sqrt(2.0)          # the study specimen: half the disks of configs/shear-band.toml
#: the specimens: base config and overrides (the platen velocity scaled with the height keeps
#: the strain rate, so the same steps reach the strain limit)
SPECIMENS = {
    "study": ("configs/shear-band.toml", [f"specimen.height = {0.275 * SCALE:.6g}",
                                          f"specimen.width = {0.1375 * SCALE:.6g}",
                                          f"loading.platen_velocity = {0.1 * SCALE:.6g}"]),
    "large": ("configs/shear-band.toml", []),
    "fast": ("configs/quick.toml", ["particles.rolling_friction = 0.2", "loading.strain_limit = -0.03",
                                    "loading.snapshots = 0"]),
}
ZONE_FRICTION = 0.3   # as configs/shear-band.toml's weak zone
ZONE_RADIUS = 6.0     # mean diameters
#: the seeded rule draws the zone's centre uniformly in this fraction range of the width and the
#: height: a 6-diameter zone stays inside the study specimen, clear of the platens
SEEDED_RANGE = (0.3, 0.7)
SEEDED_SALT = 16      # mixed with the seed, so the draw is not the generator's own sequence
VARIANTS = {
    "none": ("No imperfection", "every disk alike"),
    "centre": ("Weak zone at the centre", f"friction x {ZONE_FRICTION:g} within {ZONE_RADIUS:g} mean diameters of "
               "the specimen's centre (x = y = 0.5 of its box)"),
    "seeded": ("Weak zone drawn from the seed", f"friction x {ZONE_FRICTION:g} within {ZONE_RADIUS:g} mean diameters "
               f"of a point drawn from the seed (`seeded_position`: numpy default_rng([{SEEDED_SALT}, seed]), x and y "
               f"uniform in {SEEDED_RANGE[0]:g}-{SEEDED_RANGE[1]:g} of the box)"),
    "large": ("No imperfection, twice the disks", "every disk alike; configs/shear-band.toml's full size"),
    "large_centre": ("Weak zone at the centre, twice the disks", f"friction x {ZONE_FRICTION:g} within "
                     f"{ZONE_RADIUS:g} mean diameters of the specimen's centre; configs/shear-band.toml's full size"),
    "ordered": ("No imperfection, disks numbered in space", "every disk alike; the disks numbered cell by cell "
                "(`generate.spatial_order = true`)"),
}
#: the variants on configs/shear-band.toml's full-size specimen (not with --fast)
LARGE = ("large", "large_centre")
#: the size comparisons: (variant at the study's size, the same rule at full size, what they share)
SIZE_PAIRS = (("none", "large", "no imperfection"), ("centre", "large_centre", "the centre weak zone"))
#: compared per pair: the primary band (one value a run: independent samples) and every band
SIZE_QUANTITIES = (("inclination_primary_deg", "inclination, primary band (deg)"),
                   ("thickness_primary_d50", "thickness, primary band (d50)"),
                   ("inclination_all_deg", "inclination, all bands (deg)"),
                   ("thickness_all_d50", "thickness, all bands (d50)"))
#: published band thickness in d50 (the page's literature section names the sources)
LITERATURE_THICKNESS = (7.0, 16.0)


def seeded_position(seed: int) -> tuple[float, float]:
    """The weak zone's centre (x, y as fractions of the specimen's box) of the ``seeded``
    variant: drawn from the seed alone, never from a result."""
    rng = np.random.default_rng([SEEDED_SALT, int(seed)])
    lo, hi = SEEDED_RANGE
    x, y = rng.uniform(lo, hi, size=2)
    return float(round(x, 4)), float(round(y, 4))


def spec_text(variant: str, specimen: str, seeds: list[int]) -> str:
    """The sweep spec (docs/sweep.md) of one variant over ``seeds``."""
    base, sets = SPECIMENS["large" if variant in LARGE else specimen]
    sets = list(sets)
    vary = [("seed", "generate.seed", list(seeds))]
    combine = "grid"
    sets.append(f"generate.spatial_order = {'true' if variant == 'ordered' else 'false'}")
    if variant in ("none", "large", "ordered"):
        sets.append("loading.weak_zone_friction = 1.0")
    else:
        sets += [f"loading.weak_zone_friction = {ZONE_FRICTION}", f"loading.weak_zone_radius = {ZONE_RADIUS}"]
        if variant in ("centre", "large_centre"):
            sets += ["loading.weak_zone_x = 0.5", "loading.weak_zone_y = 0.5"]
        else:
            pos = [seeded_position(s) for s in seeds]
            vary += [("zone_x", "loading.weak_zone_x", [p[0] for p in pos]),
                     ("zone_y", "loading.weak_zone_y", [p[1] for p in pos])]
            combine = "zip"
    lines = [f"# band study, variant {variant}: {VARIANTS[variant][1]} (written by scripts/band_study.py)",
             f'base = "{(ROOT / base).as_posix()}"', f"name = \"band-study-{variant}\"", f'combine = "{combine}"',
             "set = [" + ", ".join(json.dumps(s) for s in sets) + "]", ""]
    for label, key, values in vary:
        lines += ["[[vary]]", f'key = "{key}"', f'label = "{label}"', f"values = {json.dumps(values)}", ""]
    return "\n".join(lines)


def run_variant(variant: str, specimen: str, seeds: list[int], out: Path, workers: int | None, log=print) -> dict:
    """Write the variant's spec, run its sweep (resuming), and its ensemble; returns
    {"variant", "spec", "sweep", "wall_s", "result" (of ensemble.write)}."""
    spec = out / "specs" / f"{variant}.toml"
    spec.parent.mkdir(parents=True, exist_ok=True)
    spec.write_text(spec_text(variant, specimen, seeds))
    t0 = time.perf_counter()
    res = S.run_sweep(spec, out / variant, workers=workers,
                      on_result=lambda name, r: log(f"  {variant}/{name}: {r['status']} {r['action']} "
                                                    f"({r['wall_s']:.1f} s){' ' + r['error'] if r['error'] else ''}"))
    wall = time.perf_counter() - t0
    title = VARIANTS[variant][0]
    ens = E.write([out / variant], out / variant / "ensemble", title=title)
    return {"variant": variant, "spec": spec, "sweep": res, "wall_s": wall, "result": ens}


# ------------------------------------------------------------------------------------------------
# the page


def _pm(d: dict, spec: str = ".3g") -> str:
    return E._pm(d, spec)


def falls(st: dict) -> str:
    """Where the variant's bands fall, from its statistics: inclination against the theories,
    thickness against the literature's range."""
    inc, t, bt = st["inclination_all_deg"], st["between"]["t"], st["between"]
    if not inc["n"]:
        return "No band was detected in any run, so there is nothing to place."
    parts = [f"The {inc['n']} band(s) lean {_pm(inc)} deg from σ3"]
    if t["n"]:
        near = max(bt["nearest"].items(), key=lambda kv: kv[1])[0] if bt["nearest"] else None
        names = {k: label.split(" ")[0] for k, label in E.THEORIES}
        parts.append(f"; on the scale of each run's own angles (0 at Roscoe, 1/2 at Arthur, 1 at Mohr-Coulomb) they "
                     f"sit at t = {_pm(t, '.2f')}: {bt['between']} of {bt['bands']} between Roscoe and "
                     f"Mohr-Coulomb, {bt['below_roscoe']} below Roscoe, {bt['above_mohr_coulomb']} above "
                     f"Mohr-Coulomb, most often nearest to {names.get(near, near)}")
    th = st["thickness_all_d50"]
    if th["n"]:
        lo, hi = LITERATURE_THICKNESS
        where = ("inside" if lo <= th["mean"] <= hi else "below" if th["mean"] < lo else "above")
        parts.append(f". Their thickness, {_pm(th)} d50, is {where} the published {lo:g}-{hi:g} d50")
    return "".join(parts) + "."


def threshold_note(st: dict) -> str:
    """Whether the detection's secondary-band threshold decides the count in this variant."""
    two, left, k, t = st["second_contrast_ratio"], st["left_out_contrast_ratio"], E.NEAR_THRESHOLD, B.SECONDARY_CONTRAST
    parts = [f"A band's run must hold {B.MIN_RUN_SIGMAS:g} background sigmas x nodes (`band.MIN_RUN_SIGMAS`, set from "
             f"the noise model: docs/report.md) and be {B.MIN_LENGTH_WIDTHS:g} of the width long "
             f"(`band.MIN_LENGTH_WIDTHS`). A second band must reach {t:g} of the primary's contrast "
             "(`band.SECONDARY_CONTRAST`)."]
    parts.append(f" The second bands found reach {_pm(two, '.2f')}." if two["n"] else " No run has a second band.")
    parts.append(f" The strongest candidates it left out reach {_pm(left, '.2f')}." if left["n"] else
                 " It left no candidate out (the search stops at a candidate that is not localised: those are not "
                 "counted here).")
    parts.append(f" {st['near_length']} band(s) are shorter than {k:g} x that length: "
                 "the length threshold could decide them." if st["near_length"] else
                 f" No band is shorter than {k:g} x that length: the length threshold decides no band.")
    near = st["near_threshold"]
    parts.append(f" {near} of {st['runs']} run(s) have a second band or a left-out candidate within a factor {k:g} "
                 "of the secondary-contrast threshold on either side: their band count is decided by it." if near else
                 f" No run has a second band or a left-out candidate within a factor {k:g} of the secondary-contrast "
                 "threshold: that threshold does not decide these counts (the table below moves each threshold).")
    return "".join(parts)


def neighbours() -> list[dict]:
    """The detection's thresholds one step either side of their values (the step of the sweep
    that set each, docs/report.md "Band detection"; the secondary contrast and the run score by
    NEAR_THRESHOLD), one at a time."""
    k = E.NEAR_THRESHOLD
    return [{"SEARCH_SIGMAS": 5.0}, {"SEARCH_SIGMAS": 8.0},
            {"MIN_RUN_SIGMAS": B.MIN_RUN_SIGMAS / k}, {"MIN_RUN_SIGMAS": B.MIN_RUN_SIGMAS * k},
            {"MIN_LENGTH_WIDTHS": round(B.MIN_LENGTH_WIDTHS - 0.05, 3)},
            {"MIN_LENGTH_WIDTHS": round(B.MIN_LENGTH_WIDTHS + 0.05, 3)},
            {"EXTENT_LEVEL": round(B.EXTENT_LEVEL - 0.05, 3)}, {"EXTENT_LEVEL": round(B.EXTENT_LEVEL + 0.05, 3)},
            {"SECONDARY_CONTRAST": B.SECONDARY_CONTRAST / k}, {"SECONDARY_CONTRAST": B.SECONDARY_CONTRAST * k}]


def neighbours_note(members: list, st: dict) -> str:
    """The band counts of the variant's runs detected again at each threshold's neighbours
    (:func:`ensemble.recount`), as a table, and which thresholds change a count."""
    rows = E.recount(members, neighbours())
    lines = ["| threshold | value (this code's) | band count | runs whose count changes |", "| --- | --- | --- | --- |",
             f"| (as run) | | {E._counts(st['band_count'])} | |"]
    moved = []
    for r in rows:
        (name, value), = r["setting"].items()
        lines.append(f"| `band.{name}` | {value:g} ({getattr(B, name):g}) | {E._counts(r['band_count'])} | "
                     f"{r['changed']} |")
        if r["changed"]:
            moved.append(f"`{name}` = {value:g} ({r['changed']})")
    verdict = (f"A neighbouring value changes the count of some runs: {', '.join(moved)}; those thresholds decide "
               "part of this distribution." if moved else
               "No neighbouring value changes any run's count: no threshold decides this distribution.")
    return ("Each run's stored field detected again with one threshold moved one step (the others as they are):\n\n"
            + "\n".join(lines) + "\n\n" + verdict)


def run_wall(members: list) -> float:
    """The runs' own time, s: every stage's wall time (summary.json's ``wall_time_s``) summed."""
    return sum(t or 0.0 for m in members for t in (m.summary.get("wall_time_s") or {}).values())


def detection_note(members: list) -> str:
    """How many of the variant's runs the detection found no band in, by name."""
    none = [m.name for m in members if not (m.summary.get("shear_band") or {}).get("detected")]
    if not none:
        return f"It found a band in every one of the {len(members)} runs."
    return (f"It found no band in {len(none)} of the {len(members)} runs ({', '.join(none)}); whether those hold "
            "a diffuse pattern or nothing is for the fields figure to show, not for this count.")


def _agreement(a: dict, b: dict, what: str) -> str:
    if not (a["n"] and b["n"]):
        return f"{what}: not measured in both"
    se = math.sqrt(((a["sd"] or 0.0) ** 2) / a["n"] + ((b["sd"] or 0.0) ** 2) / b["n"])
    diff = b["mean"] - a["mean"]
    verdict = ("agree within the scatter (difference under two standard errors)" if abs(diff) <= 2 * se
               else "differ by more than two standard errors")
    return f"{what}: {_pm(a)} against {_pm(b)}; difference {diff:+.3g}, standard error {se:.2g}: they {verdict}"


def page_values(runs: list[dict], args, doc: Path, total_s: float, fragments: dict) -> dict:
    """Every placeholder of the page."""
    figdir = doc.with_suffix("")
    sections = []
    for r in runs:
        st, ens = r["result"]["statistics"], r["result"]
        figs = []
        for name in ("ensemble_bands.png", "ensemble_inclinations.png", "ensemble_fields.png",
                     "ensemble_stress_strain.png"):
            src = ens["dir"] / name
            if src.exists():
                figdir.mkdir(parents=True, exist_ok=True)
                dst = figdir / f"{r['variant']}-{name.removeprefix('ensemble_')}"
                shutil.copyfile(src, dst)
                figs.append(f"![{r['variant']} {name}]({figdir.name}/{dst.name})")
        left = "\n".join(f"- {n}" for n in ens["notes"]) or "none"
        sections.append(fill(fragments["variant"], {
            "title": VARIANTS[r["variant"]][0], "rule": VARIANTS[r["variant"]][1], "variant": r["variant"],
            "spec": r["spec"].relative_to(args.out).as_posix() if r["spec"].is_relative_to(args.out) else r["spec"],
            "runs": str(st["runs"]), "wall": f"{r['wall_s'] / 60:.1f}", "left_out": left,
            "table": "\n".join(E.summary_table(st)), "run_table": "\n".join(E.run_table(ens["members"])),
            "figures": "\n\n".join(figs), "falls": falls(st), "threshold": threshold_note(st),
            "neighbours": neighbours_note(ens["members"], st),
            "detection_note": detection_note(ens["members"]), "wedges": str(st["wedge"]),
            "run_wall": f"{run_wall(ens['members']) / 60:.1f}"}))
    by = {r["variant"]: r["result"]["statistics"] for r in runs}
    pairs = [(small, big, what) for small, big, what in SIZE_PAIRS if small in by and big in by]
    if pairs:
        lines = []
        for small, big, what in pairs:
            a, b = by[small], by[big]
            lines.append(f"- {what} (`{small}` against `{big}`):")
            lines += [f"  - {_agreement(a[key], b[key], label)}" for key, label in SIZE_QUANTITIES]
        size = fill(fragments["size"], {"comparison": "\n".join(lines)})
    else:
        size = fill(fragments["no_size"], {"particles": str(runs[0]["result"]["members"][0].summary.get("particles"))})
    if "ordered" in by and "none" in by:
        a, b = by["none"], by["ordered"]
        order = "\n".join(f"- {line}" for line in (
            _agreement(a["inclination_all_deg"], b["inclination_all_deg"], "inclination (deg)"),
            _agreement(a["thickness_all_d50"], b["thickness_all_d50"], "thickness (d50)"),
            _agreement(a["phi_max_deg"], b["phi_max_deg"], "φ_max (deg)"),
            _agreement(a["dilatancy_angle_deg"], b["dilatancy_angle_deg"], "ψ (deg)")))
        order = fill(fragments["order"], {"comparison": order, "none_counts": E._counts(a["band_count"]),
                                           "ordered_counts": E._counts(b["band_count"])})
    else:
        order = fill(fragments["no_order"], {})
    closing = ["| variant | runs | band count | θ from σ3 (deg) | thickness (d50) | t (0 Roscoe, 1 MC) | φ_max (deg) | "
               "ψ (deg) | runs' time (min) |", "|" + " --- |" * 9]
    for r in runs:
        st = r["result"]["statistics"]
        closing.append(" | ".join(["", VARIANTS[r["variant"]][0], str(st["runs"]), E._counts(st["band_count"]),
                                   _pm(st["inclination_all_deg"]), _pm(st["thickness_all_d50"]),
                                   _pm(st["between"]["t"], ".2f"), _pm(st["phi_max_deg"]),
                                   _pm(st["dilatancy_angle_deg"]), f"{run_wall(r['result']['members']) / 60:.1f}", ""]).strip())
    first = runs[0]["result"]["members"][0].summary
    return {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "command": "scripts/band_study.sh" + (" --fast" if args.fast else ""),
            "label": "fast (smoke test: small specimens, no clean bands)" if args.fast else "full",
            "specimen": args.specimen, "particles": str(first.get("particles")),
            "base": SPECIMENS[args.specimen][0], "overrides": ", ".join(f"`{s}`" for s in SPECIMENS[args.specimen][1])
            or "none", "seeds": f"{args.seeds}", "workers": str(args.workers or S.default_workers()),
            "total": f"{total_s / 60:.1f}",
            "run_total": f"{sum(run_wall(r['result']['members']) for r in runs) / 60:.1f}", "variants": "\n\n".join(sections), "size": size,
            "order": order,
            "closing": "\n".join(closing),
            "out": str(args.out)}


def write_page(runs: list[dict], args, doc: Path, total_s: float) -> Path:
    fragments = read_template(TEMPLATE)
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(fill(fragments["page"], page_values(runs, args, doc, total_s, fragments)) + "\n")
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fast", action="store_true", help="small specimens, seconds a run (tests the machinery)")
    ap.add_argument("--out", type=Path, default=None, help="study directory (default runs/band-study[-fast])")
    ap.add_argument("--variants", default=None, help="comma-separated, of " + ", ".join(VARIANTS) +
                    " (default none,centre)")
    ap.add_argument("--seeds", type=int, default=None, help="specimens per variant (default 8; --fast 3)")
    ap.add_argument("--workers", type=int, default=None, help="sweep workers (default one per core)")
    ap.add_argument("--doc", type=Path, default=None,
                    help="the page (default docs/shear-bands.md; --fast: OUT/shear-bands.md)")
    ap.add_argument("--specs-only", action="store_true", help="write the sweep specs and stop")
    args = ap.parse_args(argv)
    args.specimen = "fast" if args.fast else "study"
    args.seeds = args.seeds or (3 if args.fast else 8)
    args.out = (args.out or ROOT / ("runs/band-study-fast" if args.fast else "runs/band-study")).resolve()
    doc = args.doc or (args.out / "shear-bands.md" if args.fast else ROOT / "docs" / "shear-bands.md")
    variants = (args.variants or "none,centre").split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    large = [v for v in variants if v in LARGE]
    if unknown or (args.fast and large):
        print(f"error: variants {unknown or large}: choose from {', '.join(VARIANTS)} ({', '.join(LARGE)} not with --fast)",
              file=sys.stderr)
        return 2
    seeds = list(range(1, args.seeds + 1))
    if args.specs_only:
        for v in variants:
            p = args.out / "specs" / f"{v}.toml"
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(spec_text(v, args.specimen, seeds))
            print(p)
        return 0
    t0 = time.perf_counter()
    runs = []
    for v in variants:
        print(f"variant {v}: {len(seeds)} seeds -> {args.out / v}")
        runs.append(run_variant(v, args.specimen, seeds, args.out, args.workers))
        st = runs[-1]["result"]["statistics"]
        print(f"  {st['runs']} runs; bands {st['band_count']}; inclination {_pm(st['inclination_all_deg'])} deg; "
              f"thickness {_pm(st['thickness_all_d50'])} d50")
    path = write_page(runs, args, doc, time.perf_counter() - t0)
    print(f"page: {path}")
    failed = [row for r in runs for row in r["sweep"].failed]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
