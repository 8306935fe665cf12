"""``radar-repr pipeline BAG...``: replay bags through the whole ROS 2 node graph and print the
live Table II (the same numbers as ``radar-repr evaluate`` on the same bags)."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time

from radar_repr_ros import interfaces as itf
from radar_repr_ros.cli.main import UserError
from radar_repr_ros.models.paths import KINDS, weights_path
from radar_repr_ros.rows import DEFAULT_KIND, ROWS
from radar_repr_ros.viz.front import DEFAULT_MAX_CLIENTS, MAX_CLIENTS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "pipeline",
        help="replay bags through the ROS 2 node graph, print the live Table II",
        description="Run replay_node -> dsp_node -> encoder_node -> task_node, baseline_node and "
        "evaluator_node (rclpy) on BAG..., in evaluation mode (reliable QoS, no frame lost), and "
        "print Table II as the evaluator computes it. --report DIR gets the same results.json as "
        "'radar-repr evaluate --out', plus live.json (frames per stage).",
    )
    p.add_argument(
        "bags", nargs="+", metavar="BAG", help="rosbag2 bags (as for radar-repr evaluate)"
    )
    p.add_argument(
        "--model",
        default=DEFAULT_KIND,
        choices=KINDS + ("none",),
        help=f"learned row: encoder + heads kind (default {DEFAULT_KIND} = {ROWS[DEFAULT_KIND]}; "
        "none = classical row only)",
    )
    p.add_argument(
        "--weights-dir",
        default=None,
        metavar="DIR",
        help="folder with <kind>_encoder/_heads.safetensors (default: the shipped weights)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=0.0,
        help="replay speed: 1 = recorded 5 Hz, 0 = as fast as the graph keeps up (default 0)",
    )
    p.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="write the report here (as 'radar-repr evaluate --out': a previous report's files "
        "there are replaced; a run writing into DIR meanwhile is refused)",
    )
    p.add_argument(
        "--processes",
        action="store_true",
        help="one process per node (default: every node on one executor in this process)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=1800.0,
        help="give up after this many seconds (default 1800)",
    )
    p.add_argument(
        "--stall-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="stop with an error naming the stage when no frame has moved for S seconds while "
        "every node is alive (default 10; 0 = wait for --timeout)",
    )
    p.add_argument(
        "--domain-id",
        default="auto",
        metavar="auto|N",
        help="ROS domain of the run: auto (default) reserves a private one (1..101) so that two "
        "runs on a host never mix; N joins domain N (e.g. to watch it) and refuses to start when "
        "that domain already carries the graph's topics",
    )
    p.add_argument(
        "--namespace",
        default="/",
        metavar="NS",
        help="ROS namespace of every node, e.g. /drone1: topics under /drone1/radar/... (default "
        "/); two runs in one domain with different namespaces stay apart",
    )
    p.add_argument(
        "--frame-prefix",
        default="",
        metavar="P",
        help="prefix of the replayed frame ids (radar_link, base_link), e.g. drone1/",
    )
    p.add_argument(
        "--every",
        type=float,
        default=5.0,
        metavar="S",
        help="print the live table on stderr every S seconds (default 5)",
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="also run viz_node: a Foxglove WebSocket server on localhost (open "
        "ws://localhost:PORT in Foxglove, layout foxglove/radar_repr.json); with --rate 1 to "
        "watch at 5 Hz",
    )
    p.add_argument(
        "--port",
        type=int,
        default=8765,
        help="port of the --view server (default 8765; 0 = any free port)",
    )
    p.add_argument(
        "--max-clients",
        type=int,
        default=DEFAULT_MAX_CLIENTS,
        metavar="N",
        help=f"with --view: serve at most N Foxglove clients at a time (default "
        f"{DEFAULT_MAX_CLIENTS}, at most {MAX_CLIENTS}); one more is refused",
    )
    p.add_argument(
        "--record-view",
        default="",
        metavar="FILE.mcap",
        help="with --view: also write what the view serves to this MCAP file (open it in "
        "Foxglove with the same layout); written under a temporary name and renamed when the "
        "run ends; an existing file is refused without --overwrite",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace an existing --record-view file"
    )
    p.add_argument("--quiet", action="store_true", help="no live table on stderr")
    p.set_defaults(func=run, out_folder="report")


def _spec(args):
    from pathlib import Path

    from radar_repr_ros.nodes.graph import GraphSpec
    from radar_repr_ros.outputs import check_not_an_input

    if not args.rate >= 0:
        raise UserError(f"--rate must be >= 0, got {args.rate}")
    if not args.every > 0:
        raise UserError(f"--every must be > 0 seconds, got {args.every}")
    if not args.stall_timeout >= 0:
        raise UserError(f"--stall-timeout must be >= 0 seconds, got {args.stall_timeout}")
    domain = _domain_arg(args.domain_id)
    try:
        namespace = itf.normalize_namespace(args.namespace)
    except ValueError as exc:
        raise UserError(f"--namespace: {exc}") from None
    try:
        itf.check_frame_prefix(args.frame_prefix)
    except ValueError as exc:
        raise UserError(f"--frame-prefix {exc}, got {args.frame_prefix!r}") from None
    if not 0 <= args.port <= 65535:
        raise UserError(f"--port must be 0..65535, got {args.port}")
    if not 1 <= args.max_clients <= MAX_CLIENTS:
        raise UserError(f"--max-clients must be 1..{MAX_CLIENTS}, got {args.max_clients}")
    if args.record_view and not args.view:
        raise UserError("--record-view needs --view")
    record = _check_record_view(args) if args.record_view else None
    config = _bags_config(args.bags)
    model = None if args.model == "none" else args.model
    enc = heads = ""
    if model:
        enc, heads = (
            str(weights_path(model, part, args.weights_dir)) for part in ("encoder", "heads")
        )
        missing = [p for p in (enc, heads) if not Path(p).is_file()]
        if missing:
            raise UserError(
                f"no {model} weights: {missing[0]} does not exist "
                "(train them, or pass --weights-dir)"
            )
        _check_weights(model, enc, heads, config)
    if record is not None:
        check_not_an_input(record, [*args.bags, enc, heads], option="--record-view")
    return GraphSpec(
        bags=list(args.bags),
        model=model,
        encoder_weights=enc,
        heads_weights=heads,
        rate=args.rate,
        report_dir=str(args.report or ""),
        domain_id=domain,
        check_domain=domain is not None,
        namespace=namespace,
        extra=_extra(args),
        view=bool(args.view),
        view_port=int(args.port),
    )


def _extra(args) -> dict:
    extra: dict = {}
    if args.frame_prefix:
        extra["replay_node"] = {"frame_prefix": args.frame_prefix}
        extra["viz_node"] = {"frame_prefix": args.frame_prefix}
    if args.view:
        extra.setdefault("viz_node", {})["max_clients"] = int(args.max_clients)
    # the record parameter is set by _recording (a temporary sibling of --record-view)
    return extra


def _check_record_view(args):
    """The ``--record-view`` path, checked before any work (a ``.mcap`` name, not an existing file
    without ``--overwrite``, nor a device), its folder created."""
    from radar_repr_ros.outputs import check_output_file

    record = check_output_file(
        args.record_view, ".mcap", overwrite=args.overwrite, option="--record-view"
    )
    try:
        record.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(
            f"--record-view {record}: cannot create its folder: {exc.strerror or exc}"
        ) from None
    return record


class _Recording:
    """``--record-view FILE.mcap``: the view records to a hidden temporary sibling of ``FILE``
    (:func:`~radar_repr_ros.outputs.temporary_sibling`), renamed onto it once the graph closed
    the recording whole, removed otherwise (a write failed part way: a full disk)."""

    def __init__(self, target: str) -> None:
        from pathlib import Path

        from radar_repr_ros.outputs import temporary_sibling

        self.target = Path(target)
        self.tmp = temporary_sibling(self.target)

    def error(self) -> str | None:
        """Why the recording cannot be kept (after the graph closed it), or None."""
        from radar_repr_ros.viz.recording import recording_complete

        if recording_complete(self.tmp):
            return None
        return (
            f"--record-view {self.target}: the recording could not be written whole (a write "
            "failed part way: is the disk full?); the file was not written"
        )

    def settle(self) -> None:
        """Rename a whole recording into place, remove any other."""
        import os

        if self.error() is None:
            os.replace(self.tmp, self.target)
        elif os.path.lexists(self.tmp):
            os.unlink(self.tmp)


@contextlib.contextmanager
def _recording(spec, record_view: str):
    """Around the graph's run: the :class:`_Recording` of ``record_view`` (None without one).
    A whole recording is kept also when the run timed out, stalled or was interrupted (it holds
    what the view served, as the partial report holds what was evaluated)."""
    if not record_view:
        yield None
        return
    recording = _Recording(record_view)
    spec.extra.setdefault("viz_node", {})["record"] = str(recording.tmp)
    try:
        yield recording
    except BaseException:
        with contextlib.suppress(OSError):  # the run's own error is the one to report
            recording.settle()
        raise
    recording.settle()


def _domain_arg(text: str) -> int | None:
    """``--domain-id``: None for auto (reserved in :func:`run`), else an id 0..232."""
    if text == "auto":
        return None
    if not text.isdigit() or int(text) > 232:
        raise UserError(f"--domain-id must be auto or an integer 0..232, got {text!r}")
    return int(text)


def _bags_config(bags):
    """The radar config all ``bags`` share; a bad bag, a bag without frames or two configs fail
    here with one line, before any node starts (the nodes refuse a config that changes)."""
    import numpy as np

    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.models.weights import config_hash

    configs = {}
    for bag in bags:
        reader = RadarBagReader(bag)
        try:
            if reader.frame_count == 0:
                raise UserError(f"bag {bag} has no radar frames")
            pose_ns = reader.read_poses()[0]
            if pose_ns.size > 1 and not np.all(np.diff(pose_ns) > 0):
                # the evaluator refuses such poses as forged input (pose_order) and the run
                # would stall: say what is wrong with the bag instead
                back = int(np.count_nonzero(np.diff(pose_ns) <= 0))
                first = int(np.argmax(np.diff(pose_ns) <= 0)) + 1
                raise UserError(
                    f"bag {bag}: {back} of its {pose_ns.size} MOCAP pose stamps repeat or go "
                    f"back (first: pose {first}, {pose_ns[first]} ns after {pose_ns[first - 1]} "
                    "ns); the evaluator needs strictly increasing pose stamps"
                )
            configs.setdefault(config_hash(reader.config), (bag, reader.config))
        finally:
            reader.close()
    if len(configs) > 1:
        (b1, _), (b2, _) = list(configs.values())[:2]
        raise UserError(f"bags {b1} and {b2} have different radar configs: run them separately")
    return next(iter(configs.values()))[1]


def _check_weights(model: str, encoder_path: str, heads_path: str, config) -> None:
    """The checks of ``radar-repr evaluate``: heads fitted on this encoder, weights trained for
    the bags' radar config (WeightsError, a ValueError: one line, exit 2)."""
    from radar_repr_ros.models import check_heads_match, load_encoder, load_heads

    check_heads_match(
        load_encoder(model, encoder_path, config=config), load_heads(model, heads_path)
    )


def live_table(evaluator) -> str:
    from radar_repr_ros.tasks.metrics import table2

    results = evaluator.live.results()
    done = sum(b.complete for b in evaluator.live.bags)
    head = f"[pipeline] {done} frames evaluated"
    return head + ("\n" + table2(results) if results else "")


def run(args: argparse.Namespace) -> int:
    from radar_repr_ros.nodes.domain import reserve_domain

    spec = _spec(args)
    reservation = None
    if spec.domain_id is None:  # --domain-id auto: a domain no other run of ours holds meanwhile
        reservation = reserve_domain()
        spec.domain_id = reservation.domain_id
    try:
        with _recording(spec, args.record_view) as recording:
            return _run_graph(spec, args, private=reservation is not None, recording=recording)
    finally:
        if reservation is not None:
            reservation.release()


def _run_graph(spec, args: argparse.Namespace, private: bool, recording=None) -> int:
    from radar_repr_ros.nodes.graph import (
        GraphError,
        InProcessGraph,
        ProcessGraph,
        is_external_shutdown,
    )

    started = time.monotonic()
    graph = (ProcessGraph if args.processes else InProcessGraph)(spec)
    if not args.quiet:
        print(
            f"[pipeline] ROS domain {spec.domain_id}"
            + (" (private)" if private else "")
            + (f", namespace {spec.namespace}" if spec.namespace != "/" else ""),
            file=sys.stderr,
            flush=True,
        )
    if spec.view:  # in-process: the server's own port; a process: the one it was given
        port = graph.nodes["viz_node"].view.port if "viz_node" in graph.nodes else spec.view_port
        print(
            f"[pipeline] Foxglove view on ws://127.0.0.1:{port or '<any free port: its log>'}"
            " (Foxglove: Open connection; layout foxglove/radar_repr.json)",
            file=sys.stderr,
            flush=True,
        )
    tick = (
        None
        if args.quiet
        else (lambda: print(live_table(graph.evaluator) + "\n", file=sys.stderr, flush=True))
    )
    try:
        finished = graph.run(
            args.timeout, on_tick=tick, tick_s=args.every, stall_s=args.stall_timeout or None
        )
        if not finished:
            graph.evaluator.finish(partial=True)
        outcome = _outcome(graph.evaluator)  # read before close() destroys the nodes
    except GraphError:  # a stage stalled or died: the partial report, then one error line
        graph.evaluator.finish(partial=True)
        print(live_table(graph.evaluator) + "\n(partial)", flush=True)
        raise
    except (
        BaseException
    ) as exc:  # Ctrl-C, SIGTERM (Terminated), or a context shut down from outside
        if not (isinstance(exc, KeyboardInterrupt) or is_external_shutdown(exc)):
            raise
        graph.interrupted = True
        graph.evaluator.finish(partial=True)
        print(live_table(graph.evaluator) + "\n(partial: interrupted)", flush=True)
        if isinstance(exc, KeyboardInterrupt):
            raise  # keeps Terminated apart from Ctrl-C (exit 143 / 130)
        raise KeyboardInterrupt from None
    finally:
        graph.close()
        if getattr(graph, "kept_logs", None):
            print(f"radar-repr: warning: node logs kept in {graph.kept_logs}", file=sys.stderr)
    # after close(): the view has closed its recording, so its state is known before the verdict
    record_error = recording.error() if recording is not None else None
    return _final(outcome, finished, started, args, record_error)


def _outcome(evaluator) -> dict:
    """What :func:`_final` prints of the evaluator: its table, stage counts, integrity faults and
    why its report could not be written (None: written, or no ``--report``)."""
    return {
        "table": live_table(evaluator),
        "stages": evaluator.stage_counts(),
        "faults": evaluator.integrity_faults(),
        "report_error": getattr(evaluator, "report_error", None),
    }


def _final(
    outcome: dict, finished: bool, started: float, args, record_error: str | None = None
) -> int:
    """Print the table, the stage counts and the verdict; UserError (exit 2) for forged input,
    a report or a recording that could not be written, else 0 (complete) or 1 (timeout)."""
    print(outcome["table"])
    stages = outcome["stages"]
    print(
        "frames per stage: "
        + ", ".join(
            f"{n} {c['published'] if n == 'replay_node' else c.get('processed', 0)}"
            for n, c in stages.items()
        )
    )
    faults = outcome["faults"]
    report_error = outcome["report_error"]
    state = (
        "NOT COMPLETE (foreign or forged input)"
        if faults
        else "NOT COMPLETE (no report written)"
        if report_error
        else "NOT COMPLETE (no recording written)"
        if record_error
        else "complete"
        if finished
        else "PARTIAL (timeout)"
    )
    print(
        f"{state} in {time.monotonic() - started:.1f} s"
        + (f"; report: {args.report}" if args.report and not report_error else "")
    )
    if report_error:
        raise UserError(f"--report {args.report}: no report written: {report_error}")
    if record_error:
        raise UserError(record_error)
    if faults:
        from radar_repr_ros.nodes.core import describe_faults

        raise UserError(
            "the run saw foreign or forged input, its table is not trustworthy: "
            + describe_faults(faults)
        )
    return 0 if finished else 1
