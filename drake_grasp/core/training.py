"""What both trainers share (niryo.train, visuomotor.costtogo): when a run ends before its last
epoch, resumable runs, progress lines."""

from __future__ import annotations

import contextlib
import sys


def progress_line(label: str | None, done: int, total: int, every: int = 50) -> None:
    """`label: done/total images` on stderr, rewritten in place every `every` images and at the
    end (then a newline); nothing without a label."""
    if label and (done % every == 0 or done == total):
        sys.stderr.write(f"\r{label}: {done}/{total} images" + ("\n" if done == total else ""))
        sys.stderr.flush()


def check_stop_after(stop_after: int | None, epochs: int) -> None:
    """A trainer's `stop_after`: end after that epoch of the `epochs`-long schedule, whose learning
    rate still follows `epochs` (what a minutes budget did, repeated on any machine). ValueError
    unless None or 1 .. epochs."""
    if stop_after is not None and not 1 <= stop_after <= epochs:
        raise ValueError(f"--stop-after {stop_after}: must be an epoch of the schedule, 1 to --epochs {epochs}")


def early_stop(epoch: int, epochs: int, minutes: float, max_minutes: float | None, stop_after: int | None) -> str | None:
    """Why the run ends after `epoch` (1-based) with `minutes` spent, before its last epoch: the
    --stop-after epoch, or a next epoch that would pass the --max-minutes budget; None to go on."""
    if epoch >= epochs:
        return None
    if stop_after and epoch >= stop_after:
        return f"stopping after epoch {epoch} of the {epochs}-epoch schedule (--stop-after)"
    if max_minutes and minutes * (epoch + 1) / epoch > max_minutes:
        return f"stopping: the next epoch would pass the {max_minutes} min budget"
    return None


# ---- resumable runs: a checkpoint of everything the next step depends on ----------------------
class StopRequest:
    """SIGINT / SIGTERM during training, answered at the next step boundary: the first signal sets
    `requested` and says so in one line (the trainer saves its checkpoint and stops); a second one
    raises KeyboardInterrupt at once, unless a checkpoint is being written (`with
    stop.saving():`), which then finishes first. Outside the main thread (no signal handlers) it
    never fires."""

    def __init__(self, checkpoint=None):
        self.requested = None  # the signal's name once one came
        self.checkpoint = checkpoint
        self._saving = False

    def __enter__(self):
        import signal

        self._old = {}

        def handler(signum, frame):
            if self.requested:
                if self._saving:
                    return  # the stop is under way: let the checkpoint be written whole
                raise KeyboardInterrupt
            self.requested = signal.Signals(signum).name
            where = f"writing the checkpoint {self.checkpoint}" if self.checkpoint else "without a checkpoint"
            sys.stderr.write(f"\n{self.requested}: stopping after this step, {where}; "
                             "again to stop at once\n")
            sys.stderr.flush()

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, handler)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc):
        import signal

        for sig, old in self._old.items():
            if old is not None:  # None: a handler not set from Python, which cannot be put back
                signal.signal(sig, old)
        return False

    @contextlib.contextmanager
    def saving(self):
        self._saving = True
        try:
            yield
        finally:
            self._saving = False


def environment() -> dict:
    """What else changes a training step's rounding: the thread count, torch's build, the CPU's
    vector kernels. Recorded with each sitting; a resume under another one goes on (the same
    run up to rounding) and says so."""
    import torch

    return {"threads": torch.get_num_threads(), "torch": str(torch.__version__),  # a str subclass otherwise
            "cpu_capability": torch.backends.cpu.get_cpu_capability()}


def rng_state(np_rng) -> dict:
    """The random state a training step consumes: torch's global generator and a numpy Generator."""
    import torch

    return {"torch": torch.get_rng_state(), "numpy": np_rng.bit_generator.state}


def set_rng_state(state: dict, np_rng) -> None:
    import torch

    torch.set_rng_state(state["torch"])
    np_rng.bit_generator.state = state["numpy"]


def checkpoint_path(out):
    """Where a run writing the weights `out` keeps its checkpoint while it trains (removed when it
    finishes): `<out>.resume`."""
    from pathlib import Path

    return Path(f"{out}.resume")


def sittings(meta: dict) -> str | None:
    """What a model card says of a run resumed from its checkpoint (the weights' JSON `resumed` and
    `environment`): "trained in N sittings, resumed ... at epoch E, image I; ... (whether every
    sitting ran on the same threads, torch and CPU kernels)"; None for a run never stopped."""
    resumed = meta.get("resumed") or []
    if not resumed:
        return None
    envs = [meta.get("environment")] + [r.get("environment") for r in resumed]
    same = envs[0] is not None and all(e == envs[0] for e in envs)
    return (f"trained in {len(resumed) + 1} sittings, resumed from its checkpoint at "
            + "; ".join(f"epoch {r['epoch']}, image {r['image']}" for r in resumed)
            + (" (all on the same threads, torch and CPU kernels: one sitting's weights)" if same else
               " (not all on the same recorded threads, torch and CPU kernels: one sitting's weights up to "
               "rounding)"))


CHECKPOINT_FORMAT = 1


def save_checkpoint(path, state: dict) -> None:
    """torch.save through a temporary file and a rename: the file on disk is always whole (a crash
    while writing keeps the previous checkpoint)."""
    from pathlib import Path

    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"format": CHECKPOINT_FORMAT, **state}, tmp)
    tmp.replace(path)


def load_checkpoint(path, run: dict, keys=()) -> dict:
    """A checkpoint written by save_checkpoint for the same run: ValueError naming the file when it
    is unreadable, of another format, lacks one of `keys`, or is another run's (`run`: what
    decides the outcome, compared key by key)."""
    import json

    import torch

    from drake_grasp.core.store import config_differences

    try:
        # onto the CPU: a checkpoint written on a GPU then opens anywhere, and the run check says
        # when its device differs (load_state_dict puts weights and Adam's moments back on the model's)
        state = torch.load(path, map_location="cpu", weights_only=True)
        saved = state["run"]
    except FileNotFoundError:
        raise ValueError(f"--resume: {path}: no such checkpoint (it is written while a run trains and "
                         "removed when it finishes)") from None
    except Exception as e:  # noqa: BLE001 (torch raises many kinds for a damaged file)
        raise ValueError(f"--resume: {path}: not a readable checkpoint ({type(e).__name__})") from None
    fmt = state.get("format", 1)  # the first checkpoints did not say
    missing = [k for k in keys if k not in state]
    if fmt != CHECKPOINT_FORMAT or missing:
        raise ValueError(f"--resume: {path}: a checkpoint of format {fmt}"
                         f"{' without ' + ', '.join(missing) if missing else ''}, which this version "
                         f"(format {CHECKPOINT_FORMAT}) cannot go on from")
    diff = config_differences(saved, json.loads(json.dumps(run, sort_keys=True)))
    if diff:
        raise ValueError(f"--resume: {path} is another run's checkpoint (checkpoint -> this command: "
                         f"{'; '.join(diff[:3])}{'; ...' if len(diff) > 3 else ''}); give its command, "
                         "or start again with --force")
    return state
