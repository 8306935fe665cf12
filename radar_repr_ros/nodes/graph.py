"""The whole node graph from Python: all nodes on one executor, or one process per node.

This is what ``radar-repr pipeline``, ``radar-repr bench graph`` and the tests run; it stands in
for ``ros2 launch`` (``launch/radar_pipeline.launch.py`` starts the same nodes with the same
parameters on a Jazzy install).  :func:`node_parameters` is the single source of the per-node
parameters of a run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .. import interfaces as itf
from ..rows import DEFAULT_KIND, MAP_INPUTS


class GraphError(ValueError):
    """A node of the graph could not start or died (one sentence; the CLI prints it, exit 2)."""


def is_external_shutdown(exc: BaseException) -> bool:
    """``exc`` is rclpy's ``ExternalShutdownException``: the graph's context was shut down from
    outside while it ran (rclpy's signal handler, another thread).  For the CLI, which must not
    import rclpy itself."""
    from rclpy.executors import ExternalShutdownException

    return isinstance(exc, ExternalShutdownException)


MODULES = {
    "replay_node": "ReplayNode",
    "capture_node": "CaptureNode",
    "dsp_node": "DspNode",
    "encoder_node": "EncoderNode",
    "task_node": "TaskNode",
    "baseline_node": "BaselineNode",
    "evaluator_node": "EvaluatorNode",
    "viz_node": "VizNode",
    "recorder_node": "RecorderNode",
}


@dataclass
class GraphSpec:
    """What to run: bags, model (None: classical row only), weights, rate, evaluation mode."""

    bags: Sequence[str]
    model: str | None = DEFAULT_KIND
    encoder_weights: str = ""
    # torch: bit-identical to offline `radar-repr evaluate` (what the pipeline promises);
    # auto: the node's default, ONNX Runtime for the shipped export (~190 MB less memory)
    encoder_runtime: str = "torch"
    heads_weights: str = ""
    rate: float = 0.0
    evaluation: bool = True
    baseline: bool = True
    report_dir: str = ""
    backend: str = "auto"
    extra: dict = field(default_factory=dict)  # node name -> extra parameters
    domain_id: int | None = None  # ROS domain of the run (None: ROS_DOMAIN_ID or 0)
    check_domain: bool = False  # refuse to start when the domain already carries the run's topics
    exclusive: bool = True  # count foreign publishers on the run's topics (run not complete)
    namespace: str = "/"  # ROS namespace of every node ('/drone1': topics under /drone1/radar/...)
    view: bool = False  # also run viz_node (Foxglove WebSocket server), with CFAR detections on
    view_port: int = 8765  # its port (0: any free port, viz_node logs it)

    def nodes(self) -> list[str]:
        names = ["replay_node", "dsp_node"]
        if self.model:
            names += ["encoder_node", "task_node"]
        if self.baseline:
            names.append("baseline_node")
        return names + ["evaluator_node"] + (["viz_node"] if self.view else [])


def node_parameters(spec: GraphSpec) -> dict[str, dict]:
    """``{node name: {parameter: value}}`` for a run (all declared by the nodes)."""
    from ..tasks.estimators import LEARNED_ROWS

    ev = bool(spec.evaluation)
    n_subs = 1 + (1 if spec.model in ("chirp", "chirp_fft") else 0)
    params = {
        "replay_node": {
            "bags": [str(b) for b in spec.bags],
            "rate": float(spec.rate),
            "evaluation": ev,
            "min_subscribers": n_subs,
            # every other node reads /radar/config
            "min_config_subscribers": len(spec.nodes()) - 1,
        },
        # the view shows the CFAR detections: the DSP computes them only for it
        "dsp_node": {"evaluation": ev, "backend": spec.backend, "detections": bool(spec.view)},
        "encoder_node": {
            "evaluation": ev,
            "model": spec.model or DEFAULT_KIND,
            "weights": spec.encoder_weights,
            "runtime": spec.encoder_runtime,
        },
        "task_node": {
            "evaluation": ev,
            "model": spec.model or DEFAULT_KIND,
            "weights": spec.heads_weights,
        },
        "baseline_node": {"evaluation": ev},
        "evaluator_node": {
            "evaluation": ev,
            "learned": LEARNED_ROWS[spec.model] if spec.model else "",
            "baseline": bool(spec.baseline),
            "report_dir": spec.report_dir,
            "exclusive_topics": bool(spec.exclusive),
        },
        "viz_node": {"port": int(spec.view_port), "model": spec.model or DEFAULT_KIND},
    }
    for name, extra in spec.extra.items():
        params.setdefault(name, {}).update(extra)
    return {n: params[n] for n in spec.nodes()}


def _overrides(values: dict):
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in values.items()]


class InProcessGraph:
    """Every node on one SingleThreadedExecutor in its own rclpy Context."""

    def __init__(
        self, spec: GraphSpec, *, context=None, only: Sequence[str] | None = None
    ) -> None:
        import importlib

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from ._ros import use_shm_profile

        use_shm_profile()  # before the first participant of this process (and the node processes)
        self.spec = spec
        self.started_at = time.time()
        self.own_context = context is None
        self.context = context or rclpy.Context()
        if self.own_context:
            # no rclpy signal handlers: Ctrl-C and SIGTERM reach Python as KeyboardInterrupt and
            # Terminated, so the CLI tells them apart (exit 130 / 143)
            rclpy.init(
                context=self.context,
                domain_id=spec.domain_id,
                signal_handler_options=SignalHandlerOptions.NO,
            )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = {}
        self.procs: dict[str, subprocess.Popen] = {}
        try:
            if spec.check_domain:
                self._refuse_busy_domain()
            for name, values in node_parameters(spec).items():
                if only is not None and name not in only:
                    continue
                cls = getattr(
                    importlib.import_module(f"radar_repr_ros.nodes.{name}"), MODULES[name]
                )
                try:
                    self.nodes[name] = cls(
                        context=self.context,
                        parameter_overrides=_overrides(values),
                        namespace=itf.normalize_namespace(spec.namespace),
                    )
                except SystemExit as exc:  # the node's one-line start error (main_loop: FATAL)
                    raise GraphError(str(exc)) from None
                self.executor.add_node(self.nodes[name])
        except BaseException:
            self.close()
            raise

    def _refuse_busy_domain(self, listen_s: float = 1.5) -> None:
        """GraphError when another participant of this domain already has the run's topics."""
        import rclpy

        probe = rclpy.create_node("radar_repr_domain_check", context=self.context)
        try:
            deadline = time.monotonic() + listen_s  # discovery of the participants already there
            while time.monotonic() < deadline:
                self.executor.spin_once(timeout_sec=0.05)
                ours = {
                    itf.resolve_topic(t, self.spec.namespace)
                    for t in itf.TOPIC_TYPES
                    if t not in (itf.TOPIC_DIAGNOSTICS, itf.TOPIC_CLOCK)
                }
                busy = sorted(
                    t
                    for t, _ in probe.get_topic_names_and_types()
                    if t in ours and probe.count_publishers(t)
                )
                if busy:
                    raise GraphError(
                        f"ROS domain {self.context.get_domain_id()} already carries {busy[0]}"
                        " (another run, or a live radar): choose another --domain-id or"
                        " --namespace, or --domain-id auto"
                    )
        finally:
            probe.destroy_node()

    @property
    def evaluator(self):
        return self.nodes["evaluator_node"]

    def run(
        self,
        timeout_s: float = 600.0,
        on_tick: Callable[[], None] | None = None,
        tick_s: float = 2.0,
        stall_s: float | None = None,
    ) -> bool:
        """Spin until the evaluator has written its report (True) or ``timeout_s`` (False).

        ``stall_s``: GraphError once the replay has started and no counter of any stage has moved
        for ``stall_s`` seconds while every stage keeps reporting (alive, but nothing arrives:
        a stage drops every frame, or waits for one that never comes); it names that stage."""
        from .core import StallWatch, describe_faults, stalled_stage

        start = last = time.monotonic()
        watch = StallWatch(stall_s) if stall_s else None
        while not self.evaluator.finished and time.monotonic() - start < timeout_s:
            self.executor.spin_once(timeout_sec=0.05)
            self._check_processes("early", clean_exit_ok=True)
            now = time.monotonic()
            if watch is not None and watch.update(
                self._progress_signature(), now, self._oldest_report()
            ):
                faults = self.evaluator.integrity_faults()
                raise GraphError(
                    f"the graph stalled: nothing moved for {stall_s:g} s; "
                    + stalled_stage(self.evaluator.stage_counts(), self.spec.model)
                    + ("; foreign or forged input: " + describe_faults(faults) if faults else "")
                )
            if on_tick is not None and now - last >= tick_s:
                last = now
                on_tick()
        self.finished = self.evaluator.finished
        return self.finished

    def _progress_signature(self):
        """Everything that moves while frames flow (None before the replay published a frame)."""
        ev = self.evaluator
        if not ev.stages.get("replay_node", {}).get("published", 0):
            return None
        flow = (
            "seen",
            "processed",
            "published",
        )  # a fault counter that keeps rising is no progress
        return (
            tuple(sorted((n, tuple(c.get(k, 0) for k in flow)) for n, c in ev.stages.items())),
            tuple(ev.diag.counters.get(k, 0) for k in flow),
            sum(b.pose_count for b in ev.live.bags),
            sum(b.complete for b in ev.live.bags),
        )

    def _oldest_report(self) -> float:
        """The monotonic time of the stalest stage's last /diagnostics (-inf: a stage never
        reported)."""
        seen = self.evaluator.stage_seen
        return min(
            (seen.get(n, float("-inf")) for n in self.spec.nodes() if n != "evaluator_node"),
            default=float("-inf"),
        )

    def _check_processes(self, when: str, clean_exit_ok: bool) -> None:
        """GraphError naming the first node process that has exited (status 0 too, unless ok)."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None and not (clean_exit_ok and code == 0):
                raise GraphError(
                    f"node {name} exited {when} with status {code}"
                    f" (log: {self.log_dir / (name + '.log')})"
                )

    def close(self) -> None:
        import rclpy

        from .shm import remove_dead_segments

        self.kept_logs = None
        if self.procs:
            self.exit_codes = stop_processes(self.procs)
            self.procs = {}
            if remove_logs(self):
                import shutil

                shutil.rmtree(self.log_dir, ignore_errors=True)
            elif getattr(self, "own_log_dir", False):
                self.kept_logs = self.log_dir  # the caller names it (a node failed)
        for node in self.nodes.values():
            self.executor.remove_node(node)
            node.destroy_node()
        self.nodes = {}
        self.executor.shutdown(timeout_sec=1.0)
        if self.own_context:
            rclpy.try_shutdown(context=self.context)
        # shared memory of this run's participants that died without cleaning up (kill -9)
        self.removed_segments = remove_dead_segments(since=self.started_at - 1.0)


def remove_logs(graph) -> bool:
    """True when a graph's node logs can go: its own temporary folder (no ``log_dir`` given), a
    complete run or one the user interrupted (``graph.interrupted``), and every node process
    exited 0.  Otherwise (a timeout, a stall, a failed node) they stay for the post mortem, and
    ``graph.kept_logs`` names the folder."""
    ended = bool(getattr(graph, "finished", False)) or bool(getattr(graph, "interrupted", False))
    return (
        bool(getattr(graph, "own_log_dir", False))
        and ended
        and all(code == 0 for code in getattr(graph, "exit_codes", {1: 1}).values())
    )


def write_params_file(params: dict[str, dict], path: Path) -> Path:
    """A ROS 2 parameter YAML file ``{/**/node: {ros__parameters: {...}}}``: keyed by node name
    in any namespace, so that it applies under ``-r __ns:=/drone1`` too."""
    import yaml

    path.write_text(
        yaml.safe_dump(
            {f"/**/{n}": {"ros__parameters": v} for n, v in params.items()}, sort_keys=True
        )
    )
    return path


def spawn_nodes(
    params: dict[str, dict],
    names: Sequence[str],
    *,
    log_dir: Path,
    env: dict | None = None,
    namespace: str = "/",
) -> dict[str, subprocess.Popen]:
    """Start ``names`` as separate processes (``python -m radar_repr_ros.nodes.<name>``), their
    parameter file and one log per node in ``log_dir`` (the caller's folder)."""
    log_dir = Path(log_dir)
    params_file = write_params_file(params, log_dir / f"params_{names[0]}.yaml")
    procs = {}
    # the nodes end with this process, even on kill -9 (radar_repr_ros.nodes._ros.die_with_parent)
    env = dict(env or os.environ, RADAR_REPR_PARENT_PID=str(os.getpid()))
    for name in names:
        with open(log_dir / f"{name}.log", "w") as log:
            procs[name] = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    f"radar_repr_ros.nodes.{name}",
                    "--ros-args",
                    "--params-file",
                    str(params_file),
                    "-r",
                    f"__ns:={namespace}",
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
            )
    return procs


def stop_processes(procs: dict[str, subprocess.Popen], timeout_s: float = 10.0) -> dict[str, int]:
    """SIGINT every process (the nodes' clean shutdown path), then wait; returns exit codes."""
    import signal

    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait()
    return codes


class ProcessGraph(InProcessGraph):
    """One process per node; the evaluator stays in this process (it reports and decides the
    end)."""

    def __init__(self, spec: GraphSpec, *, log_dir: Path | None = None) -> None:
        params = node_parameters(spec)
        # a folder of our own (no log_dir given) is removed after a clean, complete run
        self.own_log_dir = log_dir is None
        self.finished = False
        self.log_dir = Path(log_dir or tempfile.mkdtemp(prefix="radar_graph_"))
        super().__init__(spec, only=["evaluator_node"])
        try:
            env = dict(os.environ, ROS_DOMAIN_ID=str(self.context.get_domain_id()))
            workers = [n for n in params if n not in ("evaluator_node", "replay_node")]
            ns = itf.normalize_namespace(spec.namespace)
            self.procs = spawn_nodes(params, workers, log_dir=self.log_dir, env=env, namespace=ns)
            # The replay starts only once every stage has subscribed: a node process that comes up
            # late would otherwise get the latched map history before /radar/config and drop it.
            self._wait_for_subscribers(expected_subscribers(spec))
            self.procs.update(
                spawn_nodes(params, ["replay_node"], log_dir=self.log_dir, env=env, namespace=ns)
            )
        except BaseException:
            self.close()
            raise

    def _wait_for_subscribers(self, expected: dict[str, int], timeout_s: float = 120.0) -> None:
        """Spin until ``count_subscribers(topic) >= n`` for every topic (GraphError on timeout)."""
        node = self.evaluator
        deadline = time.monotonic() + timeout_s
        while True:
            missing = {t: n for t, n in expected.items() if node.count_subscribers(t) < n}
            if not missing:
                return
            self._check_processes("at start", clean_exit_ok=False)
            if time.monotonic() > deadline:
                raise GraphError(
                    f"the node processes did not subscribe within {timeout_s:.0f} s: "
                    + ", ".join(
                        f"{t} ({node.count_subscribers(t)} of {n})" for t, n in missing.items()
                    )
                )
            self.executor.spin_once(timeout_sec=0.05)


def expected_subscribers(spec: GraphSpec) -> dict[str, int]:
    """Subscribers the worker nodes of ``spec`` open on the replay's and the DSP's topics."""
    chirp = spec.model in ("chirp", "chirp_fft")
    counts = {
        itf.TOPIC_ADC: 1 + int(chirp),
        itf.TOPIC_RD: int(spec.baseline) + int("rd" in MAP_INPUTS.get(spec.model or "", ())),
        itf.TOPIC_RA: int(spec.baseline) + int("ra" in MAP_INPUTS.get(spec.model or "", ())),
    }
    if spec.model:
        counts[itf.TOPIC_LATENT] = 1
    # relative names: the evaluator counts them in its own namespace
    return {itf.node_topic(t): n for t, n in counts.items() if n}
