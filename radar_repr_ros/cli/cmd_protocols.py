"""``radar-repr protocols``: Table II under the paper's split and on held-out recordings."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from radar_repr_ros.cli.main import UserError

DEFAULT_WALL_SEEDS = "1700-1705"
DEFAULT_TARGET_SEEDS = "1750-1755"
#: the calibration bench of the radar+cal row: ``simulate --scenario calibration`` of this seed
DEFAULT_CALIBRATION_SEED = 790
CALIBRATION_FRAMES = 8
# work budget, checked before anything is simulated or allocated: a run simulates, stores and
# evaluates every held-out recording (about 1 MiB per frame at the paper's config)
MAX_SEEDS = 100  # held-out recordings per seed option
MAX_FRAMES = 3000  # frames per held-out recording (10 min at 5 FPS)
MAX_HELDOUT_FRAMES = 24_000  # held-out frames in all (about 24 GiB of ADC data)
MAX_BOOTSTRAP = 100_000  # bootstrap draws (each draws one index per bag)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "protocols",
        help="Table II under both protocols: the paper's split and held-out recordings",
        description="Score every row twice. (1) The paper's protocol: the heads' own labelled "
        "bags (re-simulated from the recipes in the heads' metadata), each row scored only on "
        "the contiguous 1/6 test segments the heads never trained on. (2) Held-out recordings: "
        "wall and target bags simulated from seeds that no encoder or head saw (refused "
        "otherwise), every frame scored. Rows: radar (the paper's classical processing), "
        "radar+cal (the same on calibrated maps, from a simulated calibration bench) and the "
        "learned rows. Per row and task: pooled RMSE / median / IQR, a "
        "bootstrap 95 %% interval of the RMSE over bags, the median of the per-bag RMSEs and a "
        "per-bag table; against radar and radar+cal: the RMSE ratio with a paired bootstrap "
        "interval, the median of the per-bag ratios, the bags won and the RMSE on ordinary "
        "frames (gross errors excluded). Writes protocols.md, protocols.json and "
        "protocols.png to --out; bags are simulated once into --bags-dir and reused.",
    )
    p.add_argument("--out", default="reports/protocols", help="report folder")
    p.add_argument(
        "--bags-dir",
        default="bags/protocols",
        help="where the bags of both protocols are simulated (reused when their recipe matches)",
    )
    p.add_argument(
        "--methods",
        default=None,
        metavar="LIST",
        help="comma-separated rows (default: radar and every learned row with weights)",
    )
    p.add_argument("--weights-dir", default=None, metavar="DIR", help="default: shipped weights")
    p.add_argument(
        "--ft-dir",
        default=None,
        metavar="DIR",
        help='also score the fine-tuned rows in DIR (radar-repr finetune), as "<row>+FT"',
    )
    p.add_argument(
        "--wall-seeds",
        default=DEFAULT_WALL_SEEDS,
        metavar="A-B",
        help=f"held-out wall bag seeds (default {DEFAULT_WALL_SEEDS}; at most {MAX_SEEDS})",
    )
    p.add_argument(
        "--target-seeds",
        default=DEFAULT_TARGET_SEEDS,
        metavar="A-B",
        help=f"held-out target bag seeds (default {DEFAULT_TARGET_SEEDS}; at most {MAX_SEEDS})",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=120,
        help=f"frames per held-out bag (default 120, at most {MAX_FRAMES}; seeds x frames at "
        f"most {MAX_HELDOUT_FRAMES})",
    )
    p.add_argument(
        "--only",
        choices=("paper", "heldout"),
        default=None,
        help="run one protocol only (default both)",
    )
    p.add_argument(
        "--bootstrap",
        type=int,
        default=2000,
        help=f"bootstrap draws (default 2000, 100 to {MAX_BOOTSTRAP})",
    )
    p.add_argument(
        "--calibration",
        default=None,
        metavar="FILE|none",
        help="array calibration of the radar+cal row (radar-repr calibrate); default: a bench "
        f"recording (simulate --scenario calibration --seed {DEFAULT_CALIBRATION_SEED}) made "
        "in --bags-dir and calibrated; 'none': no radar+cal row",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run, out_folder="out")


def parse_seeds(text: str, what: str, max_seeds: int = MAX_SEEDS) -> list[int]:
    """``'600-605'`` -> [600, ..., 605]; ``'7,9'`` -> [7, 9] (UserError otherwise, and when
    they are more than ``max_seeds``: counted before any list is made)."""
    seeds: list[int] = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()):
            raise UserError(f"{what}: expected seeds like 600-605 or 7,9, got {text!r}")
        lo, hi = int(a), int(b) if sep else int(a)
        if hi < lo:
            raise UserError(f"{what}: the range {part.strip()!r} runs backwards")
        if len(seeds) + hi - lo + 1 > max_seeds:
            raise UserError(
                f"{what}: {text!r} names more than {max_seeds} seeds, one held-out recording "
                f"each; at most {max_seeds} per option"
            )
        seeds += range(lo, hi + 1)
    if len(set(seeds)) != len(seeds):
        raise UserError(f"{what}: a seed is listed twice in {text!r}")
    return seeds


def _training_seeds(estimators) -> dict[int, str]:
    """Every simulator seed an encoder or a head of ``estimators`` was trained on -> a name."""
    used: dict[int, str] = {}
    for est in estimators:
        for part in ("encoder", "heads"):
            model = getattr(est, part, None)
            meta = getattr(model, "meta", None) or {}
            tuned = meta.get("finetune", {})  # a "+FT" row: its bags and validation bags too
            for gen in (
                (meta.get("training", {}).get("generators", []) or [])
                + (tuned.get("generators", []) or [])
                + (tuned.get("validation_generators", []) or [])
            ):
                if isinstance(gen, dict) and "seed" in gen:
                    used.setdefault(int(gen["seed"]), f"{est.name} {part}")
    return used


def _recipe(scenario: str, seed: int, frames: int, realism: str) -> dict:
    return {"scenario": scenario, "seed": int(seed), "frames": int(frames), "realism": realism}


def _ensure_bag(path: Path, recipe: dict, quiet: bool) -> Path:
    """The bag at ``path`` simulated from ``recipe`` (reused when its generator matches)."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.sim.generate import simulate_bag

    if path.exists():
        with RadarBagReader(path) as reader:
            gen = (reader.scene or {}).get("generator", {})
        if all(gen.get(k) == v for k, v in recipe.items()):
            return path
        raise UserError(
            f"{path} exists but was simulated from {gen}, not {recipe}: remove it, or choose "
            "another --bags-dir"
        )
    if not quiet:
        print(f"[protocols] simulate {path.name}: {recipe}", file=sys.stderr, flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    simulate_bag(
        recipe["scenario"], recipe["frames"], recipe["seed"], path, realism=recipe["realism"]
    )
    return path


def _paper_bags(estimators, bags_dir: Path, quiet: bool):
    """``(bag paths, {row: heads metadata}, "")`` of the learned rows' head-fitting bags, or
    ``([], {}, reason)`` when they cannot be re-simulated by this simulator."""
    from radar_repr_ros.sim.generate import SIM_MODEL_VERSION

    learned = [e for e in estimators if hasattr(e, "heads")]
    metas = {e.name: e.heads.meta for e in learned}
    paths: dict[str, Path] = {}
    for row, meta in metas.items():
        training = meta.get("training", {})
        for name, gen in zip(
            training.get("bags", []), training.get("generators", []), strict=True
        ):
            model = int(gen.get("sim_model", -1))
            if model != SIM_MODEL_VERSION:
                why = (
                    f"{row}'s heads were fitted on bags of simulator model {model}, this "
                    f"simulator is model {SIM_MODEL_VERSION}: they cannot be re-made"
                )
                return [], {}, why
            recipe = _recipe(gen["scenario"], gen["seed"], gen["frames"], gen["realism"])
            paths[name] = _ensure_bag(bags_dir / "paper" / name, recipe, quiet)
    return list(paths.values()), metas, ""


def _calibration_file(arg: str | None, bags_dir: Path, out: Path, quiet: bool) -> Path | None:
    """The calibration file of the radar+cal row: ``arg``, None for 'none', or by default the
    bench recording of :data:`DEFAULT_CALIBRATION_SEED` simulated into ``bags_dir`` and
    calibrated into ``out/calibration.json``."""
    if arg == "none":
        return None
    if arg is not None:
        return Path(arg)
    from radar_repr_ros.cli.cmd_calibrate import calibrate_bag
    from radar_repr_ros.outputs import atomic_output

    seed = DEFAULT_CALIBRATION_SEED
    bench = _ensure_bag(
        bags_dir / "calibration" / f"bench_{seed}",
        _recipe("calibration", seed, CALIBRATION_FRAMES, "lab"),
        quiet,
    )
    calibration = calibrate_bag(bench)
    path = out / "calibration.json"
    out.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(calibration.to_dict(), indent=1) + "\n")
    if not quiet:
        print(
            f"[protocols] calibrated on {bench.name}: range bias "
            f"{calibration.range_bias_m * 1000:+.1f} mm",
            file=sys.stderr,
        )
    return path


def _check_recordings(paper_paths: list[Path], metas: dict, heldout_paths: list[Path]) -> None:
    """UserError naming both paths when a recording comes twice (:mod:`radar_repr_ros.bag.
    identity`, by content): within a row's paper-protocol bags, among the held-out bags, or as
    a held-out bag that is a paper-protocol (head-fitting) bag.  Two rows may share bags."""
    from radar_repr_ros.bag.identity import repeated_recordings, same_recording_message

    by_name = {p.name: p for p in paper_paths}
    groups = {
        f"{row} paper-protocol bag": [by_name[n] for n in meta.get("training", {}).get("bags", [])]
        for row, meta in metas.items()
    }
    for role, paths in groups.items():  # each row on its own: rows may share bags
        for repeat in repeated_recordings({role: paths}):
            raise UserError(same_recording_message(*repeat))
    groups["held-out bag"] = heldout_paths
    for repeat in repeated_recordings(groups):
        if repeat[0] == "held-out bag":  # the first bag of its recording is earlier
            raise UserError(same_recording_message(*repeat))


def _evaluate(paths, estimators, quiet: bool, desc: str):
    from tqdm import tqdm

    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.tasks.evaluate import evaluate_bag

    total = 0
    for bag in paths:
        with RadarBagReader(bag) as reader:
            total += reader.frame_count
    evaluations, dsps = [], {}
    try:
        with tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, disable=quiet) as bar:
            for bag in paths:
                evaluations.append(
                    evaluate_bag(bag, estimators, progress=bar.update, workers=2, dsp_pool=dsps)
                )
    finally:
        for dsp in dsps.values():
            dsp.close()
    return evaluations


def _only_rows(ev, rows):
    from dataclasses import replace

    return replace(ev, estimates={m: e for m, e in ev.estimates.items() if m in rows})


def paper_protocol(evaluations, metas: dict, n_boot: int):
    """The paper protocol's ProtocolResult: each learned row on its own heads' test segments,
    compared there with the reference rows (radar, radar+cal) on the same frames; the
    reference rows' own figures on those of the first learned row."""
    from radar_repr_ros.models.heads import contiguous_split
    from radar_repr_ros.tasks import protocols as pr

    by_name = {Path(ev.path).name: ev for ev in evaluations}
    frames = {n: len(ev.times_s) for n, ev in by_name.items()}
    tasks_of = {n: ev.tasks for n, ev in by_name.items()}
    present = next(iter(by_name.values())).estimates if by_name else {}
    refs = {r for r in pr.REFERENCE_ROWS if r in present}
    merged = None
    for row, meta in metas.items():
        masks = pr.paper_test_masks(meta, frames, tasks_of, contiguous_split)
        evs = [pr.masked(_only_rows(by_name[b], {row} | refs), masks[b]) for b in masks]
        res = pr.summarize("paper", evs, n_boot=n_boot)
        if merged is None:
            merged = res
            continue
        for attr in ("pooled", "per_bag", "median_of_bags", "ci"):
            getattr(merged, attr)[row] = getattr(res, attr)[row]
        for ref in refs:
            merged.versus.setdefault(ref, {})[row] = res.versus.get(ref, {}).get(row, {})
    return merged


def run(args: argparse.Namespace) -> int:
    from radar_repr_ros.cli.cmd_evaluate import build_estimators
    from radar_repr_ros.models.reproduce import PAPER_TABLE2
    from radar_repr_ros.outputs import atomic_output
    from radar_repr_ros.tasks import protocols as pr
    from radar_repr_ros.tasks.baselines import DEFAULT_MIN_RANGE_M
    from radar_repr_ros.tasks.evaluate import json_safe

    if args.frames < 50:
        raise UserError(f"--frames must be at least 50 (two 25-frame segments), got {args.frames}")
    if args.frames > MAX_FRAMES:
        raise UserError(f"--frames must be at most {MAX_FRAMES} per bag, got {args.frames}")
    if not 100 <= args.bootstrap <= MAX_BOOTSTRAP:
        raise UserError(f"--bootstrap must be 100 to {MAX_BOOTSTRAP} draws, got {args.bootstrap}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file, not a folder")
    wall = parse_seeds(args.wall_seeds, "--wall-seeds")
    target = parse_seeds(args.target_seeds, "--target-seeds")
    if (len(wall) + len(target)) * args.frames > MAX_HELDOUT_FRAMES:
        raise UserError(
            f"--wall-seeds, --target-seeds and --frames ask for {len(wall) + len(target)} "
            f"held-out bags of {args.frames} frames: more than {MAX_HELDOUT_FRAMES} frames in all"
        )
    if set(wall) & set(target):
        raise UserError(
            f"--wall-seeds and --target-seeds share seed {min(set(wall) & set(target))}"
        )
    estimators = build_estimators(
        args.methods, args.weights_dir, DEFAULT_MIN_RANGE_M, ft_dir=args.ft_dir
    )
    calibration = _calibration_file(args.calibration, Path(args.bags_dir), out, args.quiet)
    if calibration is not None:
        from radar_repr_ros.cli.cmd_evaluate import with_calibrated_row

        estimators = with_calibrated_row(estimators, str(calibration), DEFAULT_MIN_RANGE_M, "auto")
    used = _training_seeds(estimators)
    clash = sorted(set(wall + target) & set(used))
    if clash:
        raise UserError(
            f"held-out seed {clash[0]} was used to train {used[clash[0]]}: choose other seeds"
        )
    bags_dir = Path(args.bags_dir)
    results = []
    notes: list[str] = []
    paper_paths: list[Path] = []
    metas: dict = {}
    if args.only in (None, "paper"):
        paper_paths, metas, why = _paper_bags(estimators, bags_dir, args.quiet)
        if why:
            notes.append(f"paper protocol skipped: {why}")
            print(f"[protocols] {notes[-1]}", file=sys.stderr)
        elif not metas:
            notes.append("paper protocol skipped: no learned row (nothing was fitted)")
    heldout_paths: list[Path] = []
    if args.only in (None, "heldout"):
        recipes = [("wall", s) for s in wall] + [("target", s) for s in target]
        heldout_paths = [
            _ensure_bag(
                bags_dir / "heldout" / f"{sc}_{s}",
                _recipe(sc, s, args.frames, "lab"),
                args.quiet,
            )
            for sc, s in recipes
        ]
    _check_recordings(paper_paths, metas, heldout_paths)  # before the evaluations
    if metas:
        evs = _evaluate(paper_paths, estimators, args.quiet, "paper protocol")
        results.append(paper_protocol(evs, metas, args.bootstrap))
    if heldout_paths:
        evs = _evaluate(heldout_paths, estimators, args.quiet, "held-out recordings")
        results.append(pr.summarize("heldout", evs, n_boot=args.bootstrap))
    if not results:
        raise UserError("no protocol could run: " + "; ".join(notes))
    text = pr.markdown(results, PAPER_TABLE2)
    payload = {
        "protocols": [r.as_dict() for r in results],
        "notes": notes,
        "held_out_seeds": {"wall": wall, "target": target},
        "training_seeds": sorted(used),
        "calibration": str(calibration) if calibration is not None else None,
        "paper_table2": PAPER_TABLE2,
    }
    # the plot first, the tables last, each file atomically: a failure leaves no new file
    with atomic_output(out / "protocols.png") as tmp:
        pr.plot(results, tmp)
    with atomic_output(out / "protocols.json") as tmp:
        tmp.write_text(json.dumps(json_safe(payload), indent=1))
    with atomic_output(out / "protocols.md") as tmp:
        tmp.write_text("# Table II under both protocols\n\n" + text + "\n")
    print(text.split("### Per bag")[0].rstrip())
    print(f"\nreport: {out} (protocols.md, protocols.json, protocols.png)")
    return 0
