"""core.training.EpochLoop on its own, with a toy regression: the loop both trainers run (their
own tests, in test_grconvnet.py and test_costtogo.py, drive it through the real networks)."""

import os
import signal

import numpy as np
import pytest
import torch

from drake_grasp.core.store import Interrupted
from drake_grasp.core.training import EpochLoop


def toy_run(checkpoint=None, resume=False, stop_at=None, log=lambda m: None, epochs=3, stop_after=None):
    """A linear fit of 10 examples in batches of 3 (4 steps an epoch); stop_at: the step (counted
    from 1 in this call) during which SIGTERM arrives."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    xs = torch.linspace(-1, 1, 10)[:, None]
    ys = 3 * xs - 1
    model = torch.nn.Linear(1, 1)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    run = {"lr": 0.1, "epochs": epochs}
    loop = EpochLoop(model=model, optimizer=opt, scheduler=sched, rng=rng, run=run, checkpoint=checkpoint,
                     epochs=epochs, examples=10, batch_size=3, best={"loss": float("inf")}, log=log,
                     stop_after=stop_after, checkpoint_minutes=0.0)
    if resume:
        loop.resume(EpochLoop.load(checkpoint, run))
    steps = []

    def step(epoch, i):
        steps.append(1)
        if len(steps) == stop_at:
            os.kill(os.getpid(), signal.SIGTERM)
        noise = float(rng.normal(0, 0.01))  # the loop's random state is part of the checkpoint
        loss = ((model(xs[i]) - ys[i] - noise) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        return loss.item()

    def record(epoch, losses, val, minutes):
        loop.history.append({"epoch": epoch, "loss": float(np.mean(losses)), "val": val})
        if val < loop.best["loss"]:
            loop.best = {"loss": val, "epoch": epoch}

    @torch.no_grad()
    def evaluate():
        return float(((model(xs) - ys) ** 2).mean())

    loop.run(step, evaluate, record)
    return model, loop


def test_a_loop_stopped_mid_epoch_and_at_an_epochs_end_resumes_to_an_unstopped_runs_weights(tmp_path, capsys):
    whole, wl = toy_run()
    assert [h["epoch"] for h in wl.history] == [1, 2, 3] and wl.best["epoch"] in (1, 2, 3)
    ckpt = tmp_path / "toy.resume"
    with pytest.raises(Interrupted, match=r"interrupted \(SIGTERM\): epoch 2 of 3, 6 of 10 images done, saved in "
                                          r".*toy\.resume; the same command with --resume goes on from there"):
        toy_run(ckpt, stop_at=6)  # epoch 2's second step
    assert "SIGTERM: stopping after this step, writing the checkpoint" in capsys.readouterr().err
    with pytest.raises(Interrupted, match=r"epoch 3 of 3, 0 of 10 images done"):
        toy_run(ckpt, resume=True, stop_at=2)  # epoch 2's last step: saved as the start of epoch 3
    lines = []
    resumed, rl = toy_run(ckpt, resume=True, log=lines.append)
    assert lines[0].startswith(f"resuming from {ckpt}: epoch 3, 0 of 10 images done")
    assert all(torch.equal(a, b) for a, b in zip(whole.state_dict().values(), resumed.state_dict().values()))
    assert rl.history == wl.history and rl.best == wl.best
    assert [(r["epoch"], r["image"]) for r in rl.resumed] == [(2, 6), (3, 0)]
    assert rl.finished  # the finished training is saved: a stop in what follows loses no epoch
    lines.clear()
    _, again = toy_run(ckpt, resume=True, log=lines.append)  # nothing left to train
    assert lines[0].startswith(f"resuming from {ckpt}: training finished") and again.history == wl.history


def test_a_resume_of_another_run_or_past_stop_after_is_one_error(tmp_path):
    ckpt = tmp_path / "toy.resume"
    with pytest.raises(Interrupted):
        toy_run(ckpt, stop_at=6)
    with pytest.raises(ValueError, match=r"toy\.resume is another run's checkpoint \(checkpoint -> this command: "
                                         r"epochs: 3 -> 4\)"):
        toy_run(ckpt, resume=True, epochs=4)
    with pytest.raises(ValueError, match=r"--stop-after 1: the checkpoint .*toy\.resume is past it \(epoch 2, 6 images"):
        toy_run(ckpt, resume=True, stop_after=1)
    with pytest.raises(ValueError, match="resume=True needs the checkpoint to go on from"):
        EpochLoop.load(None, {})
