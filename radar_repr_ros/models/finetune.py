"""``radar-repr finetune``: the "+FT" row, encoder and heads trained together on labelled bags.

The paper freezes an unsupervised encoder and fits small heads on its latent; this departs from
that on purpose, to show the ceiling of the architecture on the same labels.  Starting from a
trained encoder and its heads, both are trained jointly on the head-fitting bags with the heads'
own rules: the same contiguous 5/6 : 1/6 split per bag (:func:`~.heads.contiguous_split`, so the
paper's protocol still scores segments neither part saw), the target tasks on visible frames only
(:mod:`radar_repr_ros.tasks.visibility`).  Each step takes a batch of wall frames (distance and
velocity) and one of target frames (target distance and angle); the loss is the mean over tasks
of the squared error in units of each task's label spread.  Validation is on whole recordings:
``val_bags`` (labelled bags of other seeds; best when the starting heads never saw them either),
or else one recording in five of each half (drawn with ``seed``), held out of training.  The
state with the lowest validation loss is kept, because the goal is recordings never seen, and the
heads' own test segments (on which the starting heads were early-stopped) would favour
memorising.  Training stops at a time budget (``minutes``: the starting evaluation, the steps and
every evaluation, the last one included, all fit in it) or when the validation loss has not
improved for ``patience`` evaluations.

The result is an ordinary encoder + heads pair of the same kind (``finetuned: true`` in both
files' metadata): the loaders, ``radar-repr evaluate`` and ``encoder_node`` read it like any
other, and :class:`~.inference.LearnedEstimator` names its row "<row>+FT".
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from radar_repr_ros.models.fit import encode_entry, entry_config, heads_meta, training_labels
from radar_repr_ros.models.heads import SEGMENT_FRAMES, HeadSet, contiguous_split
from radar_repr_ros.tasks.ground_truth import TASKS
from radar_repr_ros.tasks.visibility import TARGET_TASKS

#: the clock of the time budget, s (tests put a fake one here)
_clock = time.monotonic
#: the tasks each batch half carries
WALL_TASKS = tuple(t for t in TASKS if t not in TARGET_TASKS)


@dataclass
class _Pool:
    """The labelled frames of one half (wall or target): network inputs and labels."""

    x: np.ndarray  # (N, C, H, W) float32 network inputs
    y: dict[str, np.ndarray]  # task -> (N,) float64 label, NaN where it does not train
    test: np.ndarray  # (N,) bool: the split's test frames
    val: np.ndarray  # (N,) bool: frames of the validation recordings


def _pool(
    kind: str,
    params: dict,
    entries: list,
    tasks: Sequence[str],
    seed: int,
    *,
    hold_out: bool = True,
) -> _Pool | None:
    """The half of ``entries`` with ``tasks``; ``hold_out``: one recording in five validates
    (else none)."""
    from radar_repr_ros.models.inputs import entry_input

    with_tasks = [e for e in entries if all(t in e.meta["tasks"] for t in tasks)]
    if not with_tasks:
        return None
    x = np.concatenate([entry_input(kind, params, e, slice(None)) for e in with_tasks])
    test = contiguous_split([len(e) for e in with_tasks], seed=seed)
    n_val = max(1, len(with_tasks) // 5) if hold_out else 0
    if hold_out and len(with_tasks) < 2:
        raise ValueError(
            f"one recording with {', '.join(tasks)}: none is left to validate on; give two or "
            "more, or --val-bags"
        )
    val_bags = set(np.random.default_rng([seed, 5]).permutation(len(with_tasks))[:n_val].tolist())
    val = np.concatenate([np.full(len(e), i in val_bags) for i, e in enumerate(with_tasks)])
    y = {}
    for t in tasks:
        label, use, _ = training_labels(with_tasks, t)
        y[t] = np.where(use, label, np.nan)
    return _Pool(np.ascontiguousarray(x, np.float32), y, test, val)


def _loss(net, heads: HeadSet, pool: _Pool, idx: np.ndarray, device) -> torch.Tensor | None:
    """Mean over the pool's tasks of the squared error / label variance on frames ``idx``."""
    mean, _ = net(torch.from_numpy(pool.x[idx]).to(device))
    terms = []
    for t, label in pool.y.items():
        y = torch.from_numpy(label[idx]).to(device)
        ok = torch.isfinite(y)
        if not bool(ok.any()):
            continue
        head = heads.heads[t]
        pred = head(mean[ok])
        terms.append(torch.mean(((pred - y[ok].float()) / head.y_std) ** 2))
    return torch.stack(terms).mean() if terms else None


def validation_frames(pool: _Pool) -> np.ndarray:
    """Indices of the frames that choose the kept state: the validation recordings' frames
    outside the split's test segments."""
    return np.flatnonzero(pool.val & ~pool.test)


@torch.no_grad()
def _val_loss(net, heads: HeadSet, pools: list[_Pool], device, batch: int = 64) -> float:
    """The loss over the validation recordings' frames outside the split's test segments (which
    the paper's protocol scores: choosing the kept state on them would be choosing on the test
    set)."""
    total, n = 0.0, 0
    for pool in pools:
        idx = validation_frames(pool)
        for i in range(0, len(idx), batch):
            part = idx[i : i + batch]
            loss = _loss(net, heads, pool, part, device)
            if loss is not None:
                total += float(loss) * len(part)
                n += len(part)
    return total / n if n else math.nan


def finetune(
    kind: str,
    encoder_path: str | os.PathLike | None,
    heads_path: str | os.PathLike | None,
    bags: Sequence[str],
    out_dir: str | os.PathLike,
    *,
    minutes: float = 8.0,
    max_steps: int = 100_000,
    batch_size: int = 16,
    lr_encoder: float = 1e-4,
    lr_heads: float = 1e-3,
    eval_every: int = 100,
    patience: int = 10,
    seed: int = 0,
    cache_dir: str | None = None,
    device: str = "cpu",
    progress: bool = True,
    overwrite: bool = False,
    val_bags: Sequence[str] = (),
) -> dict:
    """Fine-tune encoder and heads of ``kind`` on ``bags``; write ``<kind>_encoder.safetensors``
    and ``<kind>_heads.safetensors`` (float32) into ``out_dir``; return the run's summary.

    Starts from ``encoder_path`` / ``heads_path`` (None: the shipped ones; heads fitted on that
    encoder).  ValueError when the bags lack a wall or a target half, or leave no test frame."""
    from tqdm import tqdm

    from radar_repr_ros.bag.identity import check_distinct_recordings
    from radar_repr_ros.models.cache import build_cache
    from radar_repr_ros.models.inference import check_heads_match, load_encoder
    from radar_repr_ros.models.paths import weights_path
    from radar_repr_ros.models.weights import (
        check_config,
        code_revision,
        read_weights,
        save_weights,
        tensors_id,
    )
    from radar_repr_ros.outputs import check_output_file

    out = Path(out_dir)
    enc_out = check_output_file(
        weights_path(kind, "encoder", out), ".safetensors", overwrite=overwrite
    )
    heads_out = check_output_file(
        weights_path(kind, "heads", out), ".safetensors", overwrite=overwrite
    )
    # the same recording twice (a copy, a symlink) would validate or test on training frames
    check_distinct_recordings({"training bag": bags, "validation bag": val_bags})
    encoder = load_encoder(kind, encoder_path, device=device)
    from radar_repr_ros.models.head_runtime import load_heads

    start_heads = load_heads(kind, heads_path)
    check_heads_match(encoder, start_heads)
    missing = [t for t in TASKS if t not in start_heads.tasks]
    if missing:
        raise ValueError(f"the starting heads {start_heads.path} lack {', '.join(missing)}")
    tensors, _ = read_weights(start_heads.path, kind=kind, part="heads")
    heads = HeadSet(list(start_heads.tasks), encoder.latent)
    heads.load_state_dict(tensors)
    entries, val_entries = [], []
    for b in tqdm([*bags, *val_bags], desc="cache", unit="bag", disable=not progress):
        e = build_cache(b, cache_dir)
        check_config(encoder.meta, entry_config(e), b)
        (entries if len(entries) < len(bags) else val_entries).append(e)
    _check_split_of(start_heads.meta, entries, seed)
    _check_disjoint(entries, val_entries)
    hold_out = not val_entries
    halves = [
        _pool(kind, encoder.params, entries, tasks, seed, hold_out=hold_out)
        for tasks in (WALL_TASKS, TARGET_TASKS)
    ]
    if any(p is None for p in halves):
        raise ValueError("fine-tuning needs wall bags (distance, velocity) and target bags")
    pools = [p for p in halves if p is not None]
    val_pools = pools
    if val_entries:
        val_pools = [
            p
            for tasks in (WALL_TASKS, TARGET_TASKS)
            if (p := _pool(kind, encoder.params, val_entries, tasks, seed, hold_out=False))
        ]
        for p in val_pools:
            p.val[:] = True
        if len(val_pools) < 2:
            raise ValueError("--val-bags needs wall bags and target bags")
    for p in pools:
        for t, label in p.y.items():
            labelled = np.isfinite(label)
            if not (labelled & p.test).any() or not (labelled & ~p.test).any():
                raise ValueError(
                    f"{t}: the {SEGMENT_FRAMES}-frame contiguous split leaves no labelled "
                    f"{'test' if not (labelled & p.test).any() else 'training'} frame (target "
                    f"frames count only where the map shows the reflector); give at least "
                    f"{2 * SEGMENT_FRAMES} frames of bags with {t}"
                )
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = encoder.net.train()
    dev = encoder.device
    heads.to(dev)
    opt = torch.optim.Adam(
        [
            {"params": net.parameters(), "lr": lr_encoder},
            {"params": heads.parameters(), "lr": lr_heads},
        ]
    )
    # training frames: outside the test segments and the validation recordings, with a label
    train_idx = [
        np.flatnonzero(~p.test & ~p.val & np.any([np.isfinite(v) for v in p.y.values()], axis=0))
        for p in pools
    ]
    # the time budget covers all the training work: the starting evaluation, the steps and the
    # evaluations, the last one included (a step is taken only when it and an evaluation after
    # it still fit)
    t0 = _clock()
    start_loss = _val_loss(net, heads, val_pools, dev)
    eval_s, step_s = _clock() - t0, 0.0  # what the last evaluation and the last step took
    best = (start_loss, 0, _state(net), _state(heads))
    step, since_best, stop, evaluated_at = 0, 0, "max_steps", 0
    budget_s = 60 * minutes

    def evaluate() -> None:
        """Score the state after ``step`` on the validation recordings; keep it when best."""
        nonlocal best, since_best, eval_s, evaluated_at
        te = _clock()
        score = _val_loss(net, heads, val_pools, dev)
        eval_s, evaluated_at = _clock() - te, step
        if score < best[0]:
            best, since_best = (score, step, _state(net), _state(heads)), 0
        else:
            since_best += 1

    # progress against the time budget (what ends a run, as a rule), steps and losses beside it
    bar = tqdm(total=round(budget_s), desc=f"finetune {kind}", unit="s", disable=not progress)
    while step < max_steps:
        if _clock() - t0 + step_s + eval_s > budget_s:
            stop = f"time budget of {minutes:g} min"
            break
        ts = _clock()
        losses = [
            _loss(net, heads, p, rng.choice(ix, size=min(batch_size, len(ix)), replace=False), dev)
            for p, ix in zip(pools, train_idx, strict=True)
        ]
        loss = torch.stack([x for x in losses if x is not None]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        step_s = _clock() - ts
        bar.n = min(round(budget_s), round(_clock() - t0))
        if step % 10 == 0:
            bar.set_postfix_str(f"step {step}, best val {best[0]:.4f}", refresh=True)
        if step % eval_every == 0:
            evaluate()
            if since_best >= patience:
                stop = f"no better validation loss for {patience} evaluations"
                break
    if step > evaluated_at:  # the steps since the last evaluation are scored, not thrown away
        evaluate()
    bar.close()
    net.load_state_dict(best[2])
    heads.load_state_dict(best[3])
    net.eval()
    wall_minutes = (_clock() - t0) / 60
    summary = {
        "from_encoder": encoder.stored_id,
        "from_heads": start_heads.path,
        "steps": step,
        "best_step": best[1],
        "val_loss_start": start_loss,
        "val_loss_best": best[0],
        "stop_reason": stop,
        "wall_minutes": wall_minutes,
        "batch_size": batch_size,
        "lr_encoder": lr_encoder,
        "lr_heads": lr_heads,
        "seed": seed,
        "device": str(dev),
    }
    enc_state = {k: v.detach().cpu() for k, v in net.state_dict().items()}
    meta = {
        k: v for k, v in encoder.meta.items() if k not in ("weights_id", "rounded_from", "dtype")
    }
    meta.update(
        weights_id=tensors_id(enc_state),
        code_revision=code_revision(),
        finetuned=True,
        finetune={
            **summary,
            "bags": [Path(e.meta["bag"]).name for e in entries],
            "generators": [e.meta.get("generator") for e in entries],
            "validation_bags": [Path(e.meta["bag"]).name for e in val_entries]
            or "one recording in five of the bags, held out of training",
            "validation_generators": [e.meta.get("generator") for e in val_entries],
        },
    )
    out.mkdir(parents=True, exist_ok=True)
    save_weights(enc_out, enc_state, meta)
    tuned = load_encoder(kind, enc_out)
    report = _report(tuned, heads, entries, seed)
    hmeta = heads_meta(
        kind, tuned, dict.fromkeys(heads.tasks), report, entries, epochs=0, seed=seed
    )
    hmeta.update(finetuned=True, finetune=summary)
    save_weights(heads_out, heads.state_dict(), hmeta)
    print(
        f"finetune {kind}: validation loss {start_loss:.4f} -> {best[0]:.4f} (step {best[1]} of "
        f"{step}, {wall_minutes:.2f} of {minutes:g} min, {stop}); wrote {enc_out} and {heads_out}"
    )
    return {"summary": summary, "report": report}


def _halves(names: Sequence[str], tasks_of) -> dict[str, list[str]]:
    return {
        half: [n for n in names if all(t in tasks_of(n) for t in tasks)]
        for half, tasks in (("wall", WALL_TASKS), ("target", TARGET_TASKS))
    }


def _check_split_of(heads_meta: dict, entries: list, seed: int) -> None:
    """ValueError unless the bags of each half come in the starting heads' order, with their
    split seed: the contiguous split draws each bag's test segments from (seed, position in its
    half), so another order or seed would move them onto frames the starting heads trained on.
    Heads that record no bags (hand-made ones) are not checked."""
    recorded = heads_meta.get("training", {}).get("bags") or []
    if not recorded:
        return
    tasks = {Path(e.meta["bag"]).name: set(e.meta["tasks"]) for e in entries}
    mine = _halves([Path(e.meta["bag"]).name for e in entries], lambda n: tasks[n])
    theirs = _halves([n for n in recorded if n in tasks], lambda n: tasks[n])
    ok = all(mine[h] == theirs[h] for h in mine) and all(n in tasks for n in recorded)
    their_seed = heads_meta.get("split", {}).get("seed", seed)
    if not ok or their_seed != seed:
        raise ValueError(
            f"the starting heads were fitted on {len(recorded)} bags ({', '.join(recorded[:3])}"
            f"{', ...' if len(recorded) > 3 else ''}) with split seed {their_seed}: give the "
            "same bags, each half in the same order, and --seed "
            f"{their_seed}, so that the paper protocol's test segments stay unseen"
        )


def _check_disjoint(entries: list, val_entries: list) -> None:
    """ValueError when a validation bag is a training bag (the same folder, or the same
    scenario and simulator seed)."""

    def keys(e):
        gen = e.meta.get("generator") or {}
        return {str(Path(e.meta["bag"]).resolve()), f"{gen.get('scenario')}:{gen.get('seed')}"}

    train = set().union(*(keys(e) for e in entries)) if entries else set()
    for e in val_entries:
        if keys(e) & (train - {"None:None"}):
            raise ValueError(f"validation bag {e.meta['bag']} is also a training bag")


def _state(module: torch.nn.Module) -> dict:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


@torch.no_grad()
def _report(encoder, heads: HeadSet, entries: list, seed: int) -> dict:
    """Per task: train and test RMSE of the fine-tuned pair on the split (the frames each task
    trains on), as ``fit-heads`` reports them."""
    heads.eval()
    latents = [encode_entry(encoder, e) for e in entries]  # once per bag, not once per task
    out = {}
    for task in heads.tasks:
        idx = [i for i, e in enumerate(entries) if task in e.meta["tasks"]]
        z = np.concatenate([latents[i] for i in idx])
        with_task = [entries[i] for i in idx]
        y, use, _ = training_labels(with_task, task)
        test = contiguous_split([len(e) for e in with_task], seed=seed)
        pred = heads.heads[task](torch.from_numpy(z)).double().numpy()

        def rmse(mask, pred=pred, y=y):
            return float(np.sqrt(np.mean((pred[mask] - y[mask]) ** 2))) if mask.any() else math.nan

        out[task] = {
            "train_rmse": rmse(use & ~test),
            "test_rmse": rmse(use & test),
            "n_train": int(np.count_nonzero(use & ~test)),
            "n_test": int(np.count_nonzero(use & test)),
            "bags": [Path(e.meta["bag"]).name for e in with_task],
        }
        print(
            f"{encoder.kind}+FT {task}: test RMSE {out[task]['test_rmse']:.4f}, train "
            f"{out[task]['train_rmse']:.4f}, {out[task]['n_train']}/{out[task]['n_test']} frames"
        )
    return out
