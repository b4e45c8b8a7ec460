"""What both trainers share (niryo.train, visuomotor.costtogo): when a run ends before its last
epoch, resumable runs (EpochLoop), progress lines."""

from __future__ import annotations

import contextlib
import sys
import time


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


class EpochLoop:
    """The loop both trainers run (niryo.train.train, visuomotor.costtogo.train) and what makes it
    resumable: epochs of `examples` in a seeded random order, `batch_size` at a time; a checkpoint
    of the whole run (weights, optimiser, schedule, random state, the epoch's order and position,
    losses, history, best) written every `checkpoint_minutes`, after each epoch and when SIGINT or
    SIGTERM stops the run at the next step (core.store.Interrupted then says where it is); and a
    resume from that file that ends with the weights and history of a run never stopped.

    The trainer builds its model, optimiser and schedule (its seeded draws in its own order), reads
    a checkpoint with `EpochLoop.load` when it goes on, makes the loop, hands it the checkpoint's
    state (`resume`), then calls `run(step, evaluate, record)`: step(epoch, indices) trains one batch
    (the indices: a tensor of the order's next ones) and returns its loss; evaluate() validates
    after each epoch; record(epoch, losses, evaluation, minutes) appends to `history`, logs, and
    replaces `best` when the epoch is better. `history` and `best` are saved with the run;
    `position_key` names the checkpoint's position in the epoch ("image" in GR-ConvNet's, whose
    checkpoints span sessions and must stay readable)."""

    KEYS = ("model", "optimizer", "scheduler", "rng", "epoch", "order", "losses", "history", "best", "resumed",
            "minutes")

    def __init__(self, *, model, optimizer, scheduler, rng, run: dict | None, checkpoint, epochs: int,
                 examples: int, batch_size: int, best: dict, log, stop_after: int | None = None,
                 max_minutes: float | None = None, checkpoint_minutes: float = 10.0, position_key: str = "position",
                 progress_every: int = 25, progress=lambda losses: ""):
        self.model, self.optimizer, self.scheduler, self.rng = model, optimizer, scheduler, rng
        self.run_record, self.checkpoint, self.epochs, self.examples = run, checkpoint, epochs, examples
        self.batch_size, self.best, self.log, self.stop_after = batch_size, best, log, stop_after
        self.max_minutes, self.checkpoint_minutes, self.position_key = max_minutes, checkpoint_minutes, position_key
        self.progress_every, self.progress = progress_every, progress
        self.history: list = []
        self.first_epoch, self.first_position, self.order, self.losses = 1, 0, None, []
        self.spent, self.resumed, self.finished = 0.0, [], False
        self.environment = environment()  # the first sitting's, once a resume has set it
        self._t0 = time.perf_counter()

    @classmethod
    def load(cls, checkpoint, run: dict, position_key: str = "position") -> dict:
        """load_checkpoint with the keys a loop's checkpoint has (ValueError naming the file where it
        is missing, damaged or another run's)."""
        if not checkpoint:
            raise ValueError("resume=True needs the checkpoint to go on from")
        return load_checkpoint(checkpoint, run, keys=cls.KEYS + (position_key,))

    def resume(self, st: dict) -> None:
        """Go on from a checkpoint's state: weights, optimiser, schedule, random state, where the
        epoch was; logs where, and in one line when this sitting's threads, torch or CPU kernels
        differ from the last one's (the weights then equal an unstopped run's up to rounding)."""
        self.model.load_state_dict(st["model"])
        self.optimizer.load_state_dict(st["optimizer"])
        self.scheduler.load_state_dict(st["scheduler"])
        set_rng_state(st["rng"], self.rng)
        self.first_epoch, self.first_position, self.spent = st["epoch"], st[self.position_key], st["minutes"]
        self.order = st["order"]
        self.losses, self.history, self.best = list(st["losses"]), st["history"], st["best"]
        self.finished = bool(st.get("finished"))  # the first checkpoints did not say
        before = st["resumed"][-1]["environment"] if st["resumed"] else st.get("environment")
        now = self.environment
        self.resumed = st["resumed"] + [{"epoch": self.first_epoch, "image": self.first_position,
                                         "minutes": self.spent, "environment": now}]
        self.environment = st.get("environment")  # the first sitting's
        self.log(f"resuming from {self.checkpoint}: " + (
            "training finished, " if self.finished else
            f"epoch {self.first_epoch}, {self.first_position} of {self.examples} images done, ")
            + f"{self.spent:.1f} min trained before")
        if before != now:
            self.log("note: " + (f"the last sitting ran on {before}, this one on {now}" if before else
                                 f"the checkpoint does not say what the last sitting ran on; this one: {now}")
                     + ": the weights equal an unstopped run's up to rounding, not to the bit")
        if self.stop_after is not None and not self.finished and self.stop_after < self.first_epoch:
            if self.stop_after == self.first_epoch - 1 and self.first_position == 0:  # what --stop-after ended
                self.finished = True
                self.log(f"stopping after epoch {self.stop_after} of the {self.epochs}-epoch schedule (--stop-after)")
            else:
                raise ValueError(f"--stop-after {self.stop_after}: the checkpoint {self.checkpoint} is past it "
                                 f"(epoch {self.first_epoch}, {self.first_position} images done)")

    def minutes(self) -> float:
        """Minutes trained, over every sitting."""
        return self.spent + (time.perf_counter() - self._t0) / 60

    def _save(self, epoch: int, position: int) -> None:
        import json

        save_checkpoint(self.checkpoint, {
            "run": json.loads(json.dumps(self.run_record, sort_keys=True)), "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(),
            "rng": rng_state(self.rng), "epoch": epoch, self.position_key: position, "order": self.order,
            "losses": list(self.losses), "history": self.history, "best": self.best, "resumed": self.resumed,
            "environment": self.environment, "finished": self.finished, "minutes": self.minutes()})

    def _stopped(self, stop, epoch: int, position: int):
        from drake_grasp.core.store import Interrupted

        sys.stderr.write("\n")
        return Interrupted(f"interrupted ({stop.requested}): epoch {epoch} of {self.epochs}, {position} of "
                           f"{self.examples} images done, saved in {self.checkpoint}; the same command with --resume "
                           "goes on from there")

    def run(self, step, evaluate, record) -> None:
        """The epochs left (none once the checkpoint says the training finished). KeyboardInterrupt
        on a stop without a checkpoint; Interrupted, after saving, on one with."""
        import torch

        from drake_grasp.core.store import Interrupted

        ckpt, bs = self.checkpoint, self.batch_size
        self._t0 = last_save = time.perf_counter()
        with StopRequest(ckpt) as stop:
            for epoch in range(self.first_epoch, self.epochs + 1 if not self.finished else self.first_epoch):
                self.model.train()
                if self.order is None:
                    self.order, self.losses = torch.from_numpy(self.rng.permutation(self.examples)), []
                for b in range(self.first_position, len(self.order), bs):
                    indices = self.order[b : b + bs]
                    self.losses.append(step(epoch, indices))
                    done = b + len(indices)
                    if b // bs % self.progress_every == 0:
                        sys.stderr.write(f"\repoch {epoch}: {done}/{len(self.order)} "
                                         f"{self.progress(self.losses[-self.progress_every:])}   ")
                        sys.stderr.flush()
                    if stop.requested and not ckpt:
                        raise KeyboardInterrupt
                    if ckpt and done < len(self.order) and (
                            stop.requested or time.perf_counter() - last_save > self.checkpoint_minutes * 60):
                        with stop.saving():
                            self._save(epoch, done)
                        last_save = time.perf_counter()
                        if stop.requested:
                            raise self._stopped(stop, epoch, done)
                self.first_position = 0
                self.scheduler.step()
                evaluation = evaluate()
                minutes = self.minutes()
                sys.stderr.write("\n")
                record(epoch, self.losses, evaluation, minutes)
                self.order = None
                why = early_stop(epoch, self.epochs, minutes, self.max_minutes, self.stop_after)
                if why:
                    self.log(why)
                    break
                if ckpt and epoch < self.epochs:
                    self.losses = []
                    with stop.saving():
                        self._save(epoch + 1, 0)
                    last_save = time.perf_counter()
                if stop.requested:
                    if not ckpt:
                        raise KeyboardInterrupt
                    if epoch < self.epochs:
                        raise self._stopped(stop, epoch + 1, 0)
            if ckpt and not self.finished:  # the training is done: a stop in what follows keeps it
                self.finished = True
                self.order, self.losses = None, []
                with stop.saving():
                    self._save(len(self.history) + 1, 0)
            if stop.requested:
                if not ckpt:
                    raise KeyboardInterrupt
                sys.stderr.write("\n")
                raise Interrupted(f"interrupted ({stop.requested}): the training is finished and saved in {ckpt}; "
                                  "the same command with --resume goes on to the held-out evaluation")
