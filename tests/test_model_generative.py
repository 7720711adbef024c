"""The generative detector (``models/flowmatch.py``, issue #26): conditional flow matching on the GT grid.

* registered: ``train --model flowmatch`` trains it, its checkpoint records the name and its settings, ``detect``
  rebuilds it and writes point clouds with a probability score, like every model (test_model_registry.py);
* the flow-matching path, target and loss on hand-computed tiny cases;
* the Euler sampler against a naive reference on known velocity fields (constant, linear: analytic
  solutions), and the straight-line property of the endpoint parameterisation;
* determinism given a seed (and independence of the batch a frame is in);
* a tiny overfit: two frames with planted occupancy, the sample's top-k precision far above chance.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest
import torch
from conftest import tiny_config, write_dataset
from dataset_world import run_cli

from denserradar.errors import ConfigError
from denserradar.models.config import FlowMatchConfig, ModelConfig
from denserradar.models.flowmatch import (
    FlowMatchNet,
    FlowMatchTask,
    euler_integrate,
    flowmatch_config,
    fold_to_native,
    frame_noise,
    interpolate,
    sample_occupancy,
    velocity_from_endpoint,
)
from denserradar.train.config import TrainConfig


def make_task(*, widths=(8, 8, 16, 16), doppler_bins=4, lr=3e-3, **flowmatch) -> FlowMatchTask:
    model = ModelConfig(name="flowmatch", widths=list(widths), flowmatch=FlowMatchConfig(**flowmatch))
    task = FlowMatchTask(model, TrainConfig(amp="off", lr=lr, warmup_steps=0), doppler_bins=doppler_bins)
    task.configure()
    task.setup()
    return task


def planted_batch(*, frames=2, d=4, r=8, e=4, a=8, objects=4, seed=0) -> dict:
    """Radar noise with ``objects`` bright native cells per frame; the GT occupies 3 of the 8 fine children
    of each bright cell (as conftest's datasets), every voxel observed."""
    g = torch.Generator().manual_seed(seed)
    radar = torch.randn((frames, d, r, e, a), generator=g)
    target = torch.zeros((frames, 2 * r, 2 * e, 2 * a))
    for b in range(frames):
        cells = torch.stack([torch.randint(0, n, (objects,), generator=g) for n in (r, e, a)], 1)
        for ri, ei, ai in cells.tolist():
            radar[b, :, ri, ei, ai] += 6.0
            for dr, de, da in ((0, 0, 0), (1, 1, 1), (1, 0, 1)):
                target[b, 2 * ri + dr, 2 * ei + de, 2 * ai + da] = 1.0
    return {"input": radar, "target": target, "mask": torch.ones_like(target, dtype=torch.bool),
            "key": [f"1/{i + 1:05d}" for i in range(frames)]}


def top_k_precision(score: torch.Tensor, target: torch.Tensor) -> float:
    """Mean over frames of the fraction of GT voxels among the top-|GT| scores."""
    out = []
    for s, t in zip(score, target):
        k = int(t.sum())
        top = torch.topk(s.flatten(), k).indices
        out.append(float(t.flatten()[top].sum()) / k)
    return sum(out) / len(out)


# ---------------------------------------------------------------------------------------------- registry


def test_flowmatch_is_registered_trains_and_detects_through_the_commands(tmp_path):
    from denserradar.io.predictions import COLUMNS_FILE, list_frames, read_frame
    from denserradar.models import registry
    from denserradar.train.checkpoint import load_checkpoint, task_from_checkpoint
    from denserradar.train.loop import train

    assert registry.task_class("flowmatch") is FlowMatchTask
    write_dataset(tmp_path / "data", tmp_path / "gt", sequences=("1",), frames=8)
    cfg = tiny_config({"model": {"name": "flowmatch", "flowmatch": {"sampling_steps": 3, "sampling_seed": 5}},
                       "train": {"steps": 2, "val_every": 2, "checkpoint_every": 2}})
    ckpt = train(cfg, data=tmp_path / "data", gt_dir=tmp_path / "gt", out_dir=tmp_path / "run", device="cpu",
                 progress=False)
    loaded = load_checkpoint(ckpt)
    assert loaded["task"] == "flowmatch"
    task = task_from_checkpoint(loaded)
    assert isinstance(task, FlowMatchTask)
    assert (task.config.sampling_steps, task.config.sampling_seed) == (3, 5)
    run_cli(["detect", tmp_path / "data", tmp_path / "det", "--checkpoint", ckpt, "--frames", "all",
             "--device", "cpu", "--no-progress"])
    columns = json.loads((tmp_path / "det" / COLUMNS_FILE).read_text())
    assert columns["method"] == "flowmatch" and columns["score_description"] == "probability"
    frames = list_frames(tmp_path / "det")
    assert len(frames) == 8
    for k in frames:
        pts = read_frame(tmp_path / "det", k)
        assert pts.shape[1] == 6 and len(pts) > 0
        assert (pts[:, 5] > 0).all() and (pts[:, 5] < 1).all()  # a probability-like score per point


def test_train_model_help_lists_flowmatch():
    from pathlib import Path

    from denserradar.train import commands

    assert "flowmatch" in Path(commands.__file__).read_text()


def test_flowmatch_section_leaves_other_models_config_hash_unchanged():
    """A DenserRadar / RPD-Net config dumps without the flowmatch section (finished runs keep their hash);
    a flowmatch config keeps it, so its checkpoint rebuilds the same sampler."""
    assert "flowmatch" not in ModelConfig().model_dump()
    assert "flowmatch" not in ModelConfig(name="rpdnet").model_dump()
    dumped = ModelConfig(name="flowmatch", flowmatch={"sampling_steps": 4}).model_dump(mode="json")
    assert ModelConfig.model_validate(dumped).flowmatch.sampling_steps == 4


@pytest.mark.parametrize("section, word", [({"sampling_steps": 0}, "sampling_steps"),
                                           ({"samples": 0}, "samples"),
                                           ({"loss": "l2"}, "loss"),
                                           ({"sampling_step": 2}, "sampling_step")])
def test_bad_flowmatch_config_is_one_clear_error(section, word):
    with pytest.raises(ConfigError) as err:
        flowmatch_config(SimpleNamespace(flowmatch=section))
    msg = str(err.value)
    assert "\n" not in msg and "model.flowmatch" in msg and word in msg


def test_bad_flowmatch_config_is_one_line_on_the_command_line(tmp_path, capsys):
    from denserradar.cli import main

    write_dataset(tmp_path / "data", tmp_path / "gt", sequences=("1",), frames=4)
    (tmp_path / "c.yaml").write_text("model: {name: flowmatch, flowmatch: {sampling_steps: 0}}\n")
    with pytest.raises(SystemExit) as exc:
        main(["-q", "train", "--data", str(tmp_path / "data"), "--gt", str(tmp_path / "gt"), "--out",
              str(tmp_path / "run"), "--config", str(tmp_path / "c.yaml")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "sampling_steps" in err


def test_net_refuses_fields_off_the_grid():
    net = FlowMatchNet(4, widths=(4, 4, 8, 8))
    radar = torch.zeros(1, 4, 4, 2, 4)
    with pytest.raises(ValueError, match="not on the ×2 grid"):
        net(radar, torch.zeros(1, 8, 4, 7), torch.zeros(1))
    with pytest.raises(ValueError, match="expected radar"):
        net(torch.zeros(1, 3, 4, 2, 4), torch.zeros(1, 8, 4, 8), torch.zeros(1))
    assert net(radar, torch.zeros(1, 8, 4, 8), torch.zeros(1)).shape == (1, 1, 8, 4, 8)


# ---------------------------------------------------------------------------------------------- path and loss


def test_fold_to_native_puts_each_native_cells_children_in_its_channels():
    field = torch.arange(2 * 4 * 2 * 6, dtype=torch.float32).reshape(2, 4, 2, 6)
    folded = fold_to_native(field, 2)
    assert folded.shape == (2, 8, 2, 1, 3)
    for b, c, r, e, a in [(0, 0, 0, 0, 0), (1, 7, 1, 0, 2), (0, 5, 1, 0, 1), (1, 2, 0, 0, 1)]:
        i, j, k = c // 4, (c // 2) % 2, c % 2  # channel (i·2 + j)·2 + k
        assert folded[b, c, r, e, a] == field[b, 2 * r + i, 2 * e + j, 2 * a + k]


def test_path_and_target_velocity_hand_computed():
    x0 = torch.tensor([[1.0, -2.0, 0.5]])
    x1 = torch.tensor([[0.0, 1.0, 1.0]])
    t = torch.tensor([0.25])
    torch.testing.assert_close(interpolate(x0, x1, t), torch.tensor([[0.75, -1.25, 0.625]]))
    # the velocity that reaches x1 from x_t on the straight line is the target u = x1 - x0
    x_t = interpolate(x0, x1, t)
    torch.testing.assert_close(velocity_from_endpoint(x1, x_t, t), x1 - x0)
    torch.testing.assert_close(velocity_from_endpoint(torch.full_like(x1, 0.5), x_t, t),
                               torch.tensor([[(0.5 - 0.75) / 0.75, (0.5 + 1.25) / 0.75, (0.5 - 0.625) / 0.75]]))


class ConstantLogits(torch.nn.Module):
    """A stand-in network whose endpoint logit is ``value`` everywhere."""

    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, radar, x_t, t):
        return torch.full((x_t.shape[0], 1, *x_t.shape[1:]), self.value)


def test_velocity_mse_loss_hand_computed():
    """Endpoint 0.5 everywhere (logit 0), x1 in {0, 1}: v̂ - u = (0.5 - x1) / (1 - t), so every voxel's squared
    error is 0.25 / (1 - t)²; at t = 0.5 (frame 0) 1.0, at t = 0 (frame 1) 0.25: mean 0.625."""
    task = make_task(widths=(4, 4, 8, 8), loss="velocity_mse")
    target = torch.tensor([[[[0.0, 1.0], [1.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]]]] * 2)  # (2, 2, 2, 2)
    batch = {"input": torch.zeros(2, 4, 1, 1, 1), "target": target, "mask": torch.ones_like(target, dtype=torch.bool),
             "key": ["a/00001", "a/00002"]}
    x0 = torch.linspace(-1.5, 2.0, 16).reshape(2, 2, 2, 2)
    loss, parts = task.loss(batch, x0, torch.tensor([0.5, 0.0]), net=ConstantLogits(0.0))
    assert float(loss) == pytest.approx(0.625, rel=1e-6)
    assert parts["velocity_mse"] == pytest.approx(0.625, rel=1e-6)
    # the floor on 1 - t: at t = 0.99 the velocity divides by min_time_gap = 0.05 (no longer the identity)
    loss, _ = task.loss(batch, x0, torch.tensor([0.99, 0.99]), net=ConstantLogits(0.0))
    errors = [((0.5 - (0.01 * a + 0.99 * b)) / 0.05 - (b - a)) ** 2
              for a, b in zip(x0.flatten().tolist(), target.flatten().tolist())]
    assert float(loss) == pytest.approx(sum(errors) / len(errors), rel=1e-5)


def test_hybrid_loss_is_denserradars_on_the_endpoint():
    from denserradar.models.losses import hybrid_loss

    task = make_task(widths=(4, 4, 8, 8))
    batch = planted_batch(frames=1, r=4, e=2, a=4, objects=2)
    x0, t = task.training_noise(tuple(batch["target"].shape), step=3)
    loss, _ = task.loss(batch, x0, t, net=ConstantLogits(-1.0))
    lc = task.model_config.loss
    want, _ = hybrid_loss([torch.full((1, 1, 8, 4, 8), -1.0)], batch["target"], None, focal_weight=lc.focal_weight,
                          alpha=lc.focal_alpha, gamma=lc.focal_gamma, smooth=lc.dice_smooth)
    torch.testing.assert_close(loss, want)


# ---------------------------------------------------------------------------------------------- sampler


def naive_euler(velocity, x0: list[float], steps: int) -> list[float]:
    """Reference: per element, plain Python floats, ``x += h v(x, t)``."""
    h, x = 1.0 / steps, list(x0)
    for k in range(steps):
        x = [xi + h * velocity(xi, k * h) for xi in x]
    return x


@pytest.mark.parametrize("steps", [1, 2, 4, 16])
def test_euler_on_a_constant_field_is_exact(steps):
    x0 = torch.tensor([[0.0, -1.0, 2.5]])
    x1 = euler_integrate(lambda x, t: torch.full_like(x, 0.75), x0, steps)
    torch.testing.assert_close(x1, x0 + 0.75)


@pytest.mark.parametrize("steps", [1, 2, 4, 64])
def test_euler_on_a_linear_field_matches_the_naive_reference_and_converges(steps):
    a = -0.8
    x0 = torch.tensor([[1.0, -2.0, 0.3]], dtype=torch.float64)
    x1 = euler_integrate(lambda x, t: a * x, x0, steps)
    ref = naive_euler(lambda x, t: a * x, x0[0].tolist(), steps)
    torch.testing.assert_close(x1[0], torch.tensor(ref, dtype=torch.float64))
    torch.testing.assert_close(x1, x0 * (1 + a / steps) ** steps)  # Euler's closed form
    assert float((x1 - x0 * math.exp(a)).abs().max()) <= 2.0 / steps  # O(h) to the analytic solution


@pytest.mark.parametrize("steps", [1, 2, 3, 4])
def test_sampler_matches_the_naive_reference(steps):
    """A time-dependent endpoint field: logit = 2 x_t - 3 t + 0.5 (per voxel), integrated naively."""
    x0 = torch.tensor([[-1.0, 0.2, 1.7, 0.0]])

    def logits(x, t):
        return 2 * x - 3 * t.reshape(-1, 1) + 0.5

    def reference_velocity(x, t):
        return (1 / (1 + math.exp(-(2 * x - 3 * t + 0.5))) - x) / (1 - t)

    h = 1.0 / steps
    x = x0[0].tolist()  # the first K - 1 steps, then the last lands on x̂1
    for k in range(steps - 1):
        x = [xi + h * reference_velocity(xi, k * h) for xi in x]
    t_last = (steps - 1) * h
    ref = [1 / (1 + math.exp(-(2 * xi - 3 * t_last + 0.5))) for xi in x]  # the last step lands on x̂1
    out = sample_occupancy(logits, x0, steps)
    torch.testing.assert_close(out[0], torch.tensor(ref), atol=1e-6, rtol=1e-6)
    # and the last step equals the plain Euler update (no special case hides a different rule)
    plain = euler_integrate(lambda x, t: velocity_from_endpoint(torch.sigmoid(logits(x, t)), x, t), x0, steps)
    torch.testing.assert_close(out, plain, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("steps", [1, 2, 4])
def test_a_constant_endpoint_is_reached_exactly_from_any_noise(steps):
    """Analytic property: with x̂1 = p fixed, dx/dt = (p - x)/(1 - t) has the straight line
    x_t = (1 - t) x0 + t p as solution, which Euler follows exactly: every sample ends at p."""
    x0 = torch.randn(3, 5, generator=torch.Generator().manual_seed(1)) * 4
    out = sample_occupancy(lambda x, t: torch.full_like(x, 0.3), x0, steps)
    torch.testing.assert_close(out, torch.full_like(x0, 1 / (1 + math.exp(-0.3))))
    x_half = euler_integrate(lambda x, t: velocity_from_endpoint(torch.full_like(x, 0.25), x, t), x0, 2)
    torch.testing.assert_close(x_half, torch.full_like(x0, 0.25))


def test_sampler_refuses_zero_steps():
    with pytest.raises(ValueError, match="steps must be >= 1"):
        sample_occupancy(lambda x, t: x, torch.zeros(1, 2), 0)


# ---------------------------------------------------------------------------------------------- determinism


def test_sampling_is_deterministic_given_the_seed_and_independent_of_the_batch():
    torch.manual_seed(0)
    task = make_task(widths=(4, 4, 8, 8), sampling_steps=2)
    task.eval_mode()
    batch = planted_batch(frames=3, r=4, e=2, a=4)
    first = task.predict(batch)
    torch.manual_seed(123)  # the global RNG plays no part
    torch.testing.assert_close(task.predict(batch), first, rtol=0, atol=0)
    alone = task.predict({k: v[1:2] for k, v in batch.items()})  # frame 1 in a batch of its own
    torch.testing.assert_close(alone[0], first[1], rtol=1e-6, atol=1e-7)
    other_seed = task.sample(batch, seed=1)
    assert not torch.equal(other_seed, first)
    assert not torch.equal(frame_noise(["1/00001"], (4,), seed=0), frame_noise(["1/00002"], (4,), seed=0))
    assert not torch.equal(frame_noise(["1/00001"], (4,), seed=0), frame_noise(["1/00001"], (4,), seed=0, sample=1))


def test_training_noise_depends_on_the_step_only():
    task = make_task(widths=(4, 4, 8, 8))
    a, ta = task.training_noise((2, 4, 2, 4), step=7)
    b, tb = task.training_noise((2, 4, 2, 4), step=7)
    c, _ = task.training_noise((2, 4, 2, 4), step=8)
    assert torch.equal(a, b) and torch.equal(ta, tb) and not torch.equal(a, c)
    assert ((0 <= ta) & (ta < 1)).all()


def test_a_resumed_task_trains_exactly_as_an_uninterrupted_one():
    """The training noise is a function of the step, so a task rebuilt from its modules' and optimizer's
    state at step 2 takes the same steps 2 and 3 as one that never stopped (checkpoint resume is exact)."""
    batch = planted_batch(frames=2, r=4, e=2, a=4)
    torch.manual_seed(0)
    straight = make_task(widths=(4, 4, 8, 8))
    for step in range(4):
        straight.training_step(batch, step)
    torch.manual_seed(0)
    first = make_task(widths=(4, 4, 8, 8))
    for step in range(2):
        first.training_step(batch, step)
    torch.manual_seed(99)  # a resumed process's global RNG is anything
    resumed = make_task(widths=(4, 4, 8, 8))
    resumed.load_state_dicts(first.state_dicts())
    resumed.optimizers["model"].load_state_dict(first.optimizers["model"].state_dict())
    for step in range(2, 4):
        resumed.training_step(batch, step)
    for (name, a), b in zip(straight.model.state_dict().items(), resumed.model.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)


# ---------------------------------------------------------------------------------------------- overfit


def test_tiny_overfit_puts_the_planted_voxels_on_top():
    """Two frames, 4 planted cells each (12 GT voxels of 1024: chance precision ~0.01). After 60 steps the
    sampled field's top-12 holds most GT voxels at 1, 2 and 4 steps."""
    torch.manual_seed(0)
    task = make_task(widths=(8, 8, 16, 16), lr=5e-3, sampling_steps=2)
    batch = planted_batch(frames=2, r=8, e=4, a=8, objects=4)
    chance = float(batch["target"].mean())
    for step in range(60):
        task.train_mode()
        task.training_step(batch, step)
    task.eval_mode()
    for steps in (1, 2, 4):
        precision = top_k_precision(task.sample(batch, steps=steps), batch["target"])
        assert precision >= 0.6 > 20 * chance, (steps, precision)


# ---------------------------------------------------------------------------------------------- configs/generative.yaml


def test_generative_and_velocity_configs_are_step_matched_on_one_folder():
    """configs/generative.yaml trains DenserRadar and flowmatch with one recipe (the same train overrides, the
    same loss weights): a step-matched comparison. configs/velocity.yaml, pointed at the same folder, reuses its
    world, GT, test worlds and DenserRadar runs (identical run config, so the same hash) and adds the
    velocity-head run, step-matched too."""
    from pathlib import Path

    from denserradar.config import config_hash
    from denserradar.pipeline.config import load_experiment_config
    from denserradar.pipeline.runner import run_config

    configs = Path(__file__).resolve().parents[1] / "configs"
    gen = load_experiment_config(configs / "generative.yaml")
    vel = load_experiment_config(configs / "velocity.yaml")
    g, v = gen.model_dump(mode="json"), vel.model_dump(mode="json")
    for section in g:
        if section != "experiment":
            assert g[section] == v[section], section
    assert g["experiment"]["test_worlds"] == v["experiment"]["test_worlds"]
    assert g["experiment"]["seeds"] == v["experiment"]["seeds"] == [0, 1, 2]
    assert set(gen.experiment.runs) == {"denserradar", "flowmatch"}
    assert set(vel.experiment.runs) == {"denserradar", "velocity_head"}
    dr = run_config(gen, gen.experiment.runs["denserradar"])
    assert run_config(vel, vel.experiment.runs["denserradar"]) == dr
    assert "flowmatch" not in dr["model"]  # DenserRadar's dump (and hash) has no flowmatch section
    fm = run_config(gen, gen.experiment.runs["flowmatch"])
    head = run_config(vel, vel.experiment.runs["velocity_head"])
    assert fm["train"] == dr["train"] == head["train"] and dr["train"]["steps"] == 480
    assert fm["model"]["name"] == "flowmatch" and fm["model"]["flowmatch"]["sampling_steps"] == 2
    assert fm["model"]["loss"] == dr["model"]["loss"]  # the same loss weights, on the endpoint
    assert head["model"]["velocity_head"] and not dr["model"]["velocity_head"]
    assert config_hash(ModelConfig.model_validate(fm["model"])) != config_hash(ModelConfig.model_validate(dr["model"]))
    # development worlds (the scale study's 101 / 202) and report worlds (505 / 606) in clear and heavy snow
    seeds = {w.synth["seed"]: w.synth.get("weather", "normal") for w in gen.experiment.test_worlds.values()}
    assert seeds == {101: "normal", 202: "heavysnow", 505: "normal", 606: "heavysnow"}


def test_demo_generative_adds_flowmatch_and_keeps_the_demos_runs():
    """`denserradar demo --generative` trains the flow-matching detector beside the demo's runs: the same world
    and recipe, one seed, a Table II row; DenserRadar's and RPD-Net's run configs are the demo's (a finished demo
    folder is reused and only flowmatch trains)."""
    from denserradar.pipeline.demo import demo_config
    from denserradar.pipeline.runner import run_config, scored_tables

    plain, gen = demo_config(), demo_config(generative=True)
    assert set(gen.experiment.runs) == {"denserradar", "rpdnet", "flowmatch"}
    for name in ("denserradar", "rpdnet"):
        assert run_config(gen, gen.experiment.runs[name]) == run_config(plain, plain.experiment.runs[name])
    fm = run_config(gen, gen.experiment.runs["flowmatch"])
    assert fm["model"]["name"] == "flowmatch" and fm["train"] == run_config(plain, plain.experiment.runs["denserradar"])["train"]
    assert gen.experiment.runs["flowmatch"].seeds == [0]
    assert "Flow matching (K = 2)" in scored_tables(gen)[0].rows and "Flow matching (K = 2)" not in scored_tables(plain)[0].rows


@pytest.mark.parametrize("override, word", [({"name": "flowmatc"}, "unknown model"),
                                            ({"name": "flowmatch", "flowmatch": {"sampling_stepz": 2}}, "sampling_stepz")])
def test_experiment_refuses_a_bad_run_override_at_load(tmp_path, override, word):
    import yaml

    from denserradar.pipeline.config import load_experiment_config

    (tmp_path / "c.yaml").write_text(yaml.safe_dump({"experiment": {"runs": {"gen": {"label": "G", "model": override}}}}))
    with pytest.raises(ConfigError, match=word) as err:
        load_experiment_config(tmp_path / "c.yaml")
    assert "run 'gen'" in str(err.value) and "\n" not in str(err.value)
