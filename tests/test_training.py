"""The trainer: it learns, is deterministic, resumes exactly, and rejects bad
input before any compute. Tiny synthetic data and a few steps keep it fast."""
import pytest
import torch
from conftest import run_cli

import robustbench_sfm as rb
from robustbench_sfm.data import synthetic as S
from robustbench_sfm.data.folder import FolderDataset
from robustbench_sfm.data.sample import collate_samples
from robustbench_sfm.errors import InputError
from robustbench_sfm.models.checkpoints import CheckpointError
from robustbench_sfm.models.sfm import SfMModel
from robustbench_sfm.models.zoo import zoo_config
from robustbench_sfm.training import recipe_for, train
from robustbench_sfm.training.trainer import _lr_factor, train_step


@pytest.fixture
def data(tiny_train_val):
    return tiny_train_val


def run(data, out, steps=3, **kw):
    train_set, val_set = data
    kw.setdefault("batch_size", 2)
    return train(kw.pop("model", "monodepth2"), out=str(out), steps=steps, dataset=train_set, val_dataset=val_set,
                 progress=False, **kw)


def weights(path):
    return rb.create_model("monodepth2", checkpoint=str(path)).state_dict()


def test_training_writes_a_loadable_checkpoint_and_validates(data, tmp_path):
    r = run(data, tmp_path / "m.safetensors")
    assert r.steps == 3 and torch.isfinite(torch.tensor(r.final_loss))
    assert set(r.validation) >= {"abs_rel", "rmse"} and r.samples_per_second > 0
    model = rb.create_model("monodepth2", checkpoint=r.checkpoint)
    assert model.config()["size"] == "demo"
    assert (tmp_path / "m.safetensors.train.pt").exists()


def test_the_training_step_fits_a_fixed_batch(data):
    """The loss, geometry and both networks form a descent path: a few Adam
    steps on one batch (augmentation off) lower that batch's loss clearly."""
    torch.manual_seed(0)
    model = rb.create_model("monodepth2")
    recipe = recipe_for(model.config(), "demo").with_(jitter_p=0.0, flip_p=0.0, tie_break_noise=False)
    batch = collate_samples([data[0][i] for i in (3, 9)])
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    model.train()
    losses = []
    for _ in range(12):
        loss, _ = train_step(model, batch, recipe, torch.Generator().manual_seed(0), learn_intrinsics=False)
        opt.zero_grad()
        loss.mean().backward()
        opt.step()
        losses.append(loss.mean().item())
    assert losses[-1] < 0.8 * losses[0]


def test_training_changes_the_weights(data, tmp_path):
    before = weights(run(data, tmp_path / "init.safetensors", steps=0).checkpoint)  # the seed's initial weights
    r = run(data, tmp_path / "m.safetensors", steps=3, batch_size=2)
    after = weights(r.checkpoint)
    changed = [k for k, v in before.items() if v.is_floating_point() and not torch.equal(after[k], v)]
    assert any(k.startswith("depth_net.") for k in changed) and any(k.startswith("pose_net.") for k in changed)


def test_same_seed_same_weights(data, tmp_path):
    a = run(data, tmp_path / "a.safetensors", seed=5)
    b = run(data, tmp_path / "b.safetensors", seed=5)
    wa, wb = weights(a.checkpoint), weights(b.checkpoint)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_resume_continues_exactly(data, tmp_path):
    straight = run(data, tmp_path / "s.safetensors", steps=4, seed=2)
    run(data, tmp_path / "r.safetensors", steps=2, seed=2)
    resumed = run(data, tmp_path / "r.safetensors", steps=4, seed=2, resume=True)
    assert resumed.steps == 4
    ws, wr = weights(straight.checkpoint), weights(resumed.checkpoint)
    assert all(torch.allclose(ws[k], wr[k], atol=1e-6) for k in ws)


def test_learned_intrinsics_start_at_the_prior_are_held_then_trained(data, tmp_path, monkeypatch):
    import robustbench_sfm.training.trainer as trainer

    demo = recipe_for(zoo_config("cc_k", "demo"), "demo")
    assert demo.k_init_focal == 0.6 and demo.k_learn_steps == 200 < demo.steps

    def learn_k_over_last(n):
        monkeypatch.setattr(trainer, "recipe_for", lambda cfg, preset: demo.with_(k_learn_steps=n))

    prior = rb.create_model("cc_k")
    prior.start_intrinsics_at_prior(0.6)
    head = lambda m: [p.detach().clone() for p in m.pose_net.decoder.net[4:6].parameters()]  # noqa: E731
    learn_k_over_last(0)
    held = rb.create_model("cc_k", checkpoint=run(data, tmp_path / "held.safetensors", model="cc_k",
                                                  steps=2).checkpoint)
    assert all(torch.equal(a, b) for a, b in zip(head(held), head(prior), strict=True))
    assert not torch.equal(held.pose_net.decoder.net[3].weight, prior.pose_net.decoder.net[3].weight)
    learn_k_over_last(2)  # of 3
    learnt = rb.create_model("cc_k", checkpoint=run(data, tmp_path / "k.safetensors", model="cc_k",
                                                    steps=3).checkpoint)
    assert not all(torch.equal(a, b) for a, b in zip(head(learnt), head(prior), strict=True))


def test_intrinsics_head_can_start_at_a_generic_camera():
    for name in ("cc_k", "tt_deit_k"):
        model = rb.create_model(name)
        h, w = model.input_size
        model.start_intrinsics_at_prior(0.6)
        images = torch.rand(2, 3, h, w)
        with torch.no_grad():
            K = model.intrinsics(images, images.flip(0))
        expected = torch.tensor([[0.6 * w, 0, w / 2], [0, 0.6 * w, h / 2], [0, 0, 1]])
        assert torch.allclose(K, expected.expand(2, 3, 3), atol=1e-4), name
    with pytest.raises(InputError, match="no intrinsics head"):
        rb.create_model("cc").start_intrinsics_at_prior(0.6)


def test_pose_net_can_start_at_forward_motion():
    # T maps target points into the source camera, so the later frame sees
    # them 1 cm closer and the earlier one 1 cm farther, whatever the input
    torch.manual_seed(0)
    for name in ("monodepth2", "tt_deit_k"):
        model = rb.create_model(name)
        h, w = model.input_size
        a, b = torch.rand(1, 3, h, w), torch.rand(1, 3, h, w)

        def t_z(model=model, a=a, b=b):
            with torch.no_grad():
                return model.pose(a, b, 1)[0, 2, 3].item(), model.pose(a, b, -1)[0, 2, 3].item()

        (later0, earlier0) = t_z()
        model.start_pose_at_forward_motion(0.01)
        (later, earlier) = t_z()
        assert later - later0 == pytest.approx(-0.01, abs=5e-4), name
        assert earlier - earlier0 == pytest.approx(0.01, abs=5e-4), name
    cfg = zoo_config("tt_deit", "demo")
    cfg["pose"]["pose_order"] = "target_first"
    with pytest.raises(InputError, match="temporal"):
        SfMModel(cfg).start_pose_at_forward_motion(0.01)


def test_every_family_takes_a_step(data, tmp_path):
    for name in ("tt_deit_k", "tt_pvt", "ct", "tc"):
        r = run(data, tmp_path / f"{name}.safetensors", model=name, steps=1)
        assert torch.isfinite(torch.tensor(r.final_loss)), name


def test_bad_input_fails_before_training(data, tmp_path):
    with pytest.raises(InputError, match="no intrinsics head.*cc_k"):
        run(data, tmp_path / "x.safetensors", model="cc", intrinsics="learned")
    other = rb.create_model("tt_deit").save(tmp_path / "other.safetensors")
    with pytest.raises(CheckpointError, match="different architecture"):
        run(data, tmp_path / "x.safetensors", init=other)
    # a folder of unrelated images: no neighbours
    import numpy as np
    from PIL import Image

    (tmp_path / "f" / "images").mkdir(parents=True)
    for i in range(2):
        Image.fromarray(np.zeros((96, 320, 3), np.uint8)).save(tmp_path / "f" / "images" / f"{i}.png")
    (tmp_path / "f" / "config.json").write_text('{"sequence": false}')
    (tmp_path / "f" / "K.txt").write_text("100 100 160 48")
    with pytest.raises(InputError, match="no neighbouring frames"):
        train("monodepth2", out=str(tmp_path / "x.safetensors"), steps=1, dataset=FolderDataset(tmp_path / "f"),
              progress=False)
    assert not (tmp_path / "x.safetensors").exists()


def test_paper_recipes_follow_the_papers():
    cc = recipe_for(zoo_config("cc", "paper"), "paper")
    tt = recipe_for(zoo_config("tt_deit", "paper"), "paper")
    pvt = recipe_for(zoo_config("tt_pvt", "paper"), "paper")
    ct = recipe_for(zoo_config("ct", "paper"), "paper")
    assert (cc.depth_optim.name, cc.depth_optim.lr, cc.batch_size, cc.epochs) == ("adam", 1e-4, 12, 20)
    assert (tt.depth_optim.name, tt.depth_optim.lr, tt.depth_optim.betas) == ("adamw", 1e-5, (0.9, 0.999))
    assert pvt.batch_size == 8 and tt.decay_at == 15 / 20 and tt.decay == 0.1
    assert (ct.depth_optim.name, ct.pose_optim.name) == ("adam", "adamw")  # each network its own recipe
    assert tt.loss.upsample == "nearest" and not tt.tie_break_noise and cc.tie_break_noise


def test_learning_rate_schedule_warms_up_then_decays():
    recipe = recipe_for(zoo_config("cc", "demo"), "demo").with_(warmup_steps=4)
    factors = [_lr_factor(recipe, step, decay_step=6) for step in range(8)]
    assert factors == pytest.approx([0.25, 0.5, 0.75, 1.0, 1.0, 1.0, 0.1, 0.1])
    assert _lr_factor(recipe.with_(warmup_steps=0), 0, decay_step=6) == 1.0


@pytest.mark.slow
def test_paper_preset_runs_a_few_steps_at_640x192(tmp_path):
    root = tmp_path / "syn"
    cfg = S.SyntheticConfig(train_sequences=1, train_frames=6, val_sequences=1, val_frames=3)
    train_set = S.SyntheticDataset("train", (192, 640), cfg, root=root, progress=False)
    for name in ("cc", "tt_deit", "tt_pvt_k"):
        r = train(name, preset="paper", out=str(tmp_path / f"{name}.safetensors"), steps=2, batch_size=2,
                  dataset=train_set, val_dataset=None, progress=False)
        assert r.steps == 2 and torch.isfinite(torch.tensor(r.final_loss))


def test_cli_train(tmp_path, rbsfm_env):
    out = run_cli(["train", "--model", "monodepth2", "--steps", "1", "--batch-size", "1",
                   "--out", str(tmp_path / "cli.safetensors"), "--data", "synthetic"], env=rbsfm_env, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / "cli.safetensors").exists()
    bad = run_cli(["train", "--model", "cc", "--intrinsics", "learned", "--out", str(tmp_path / "b.safetensors")],
                  env=rbsfm_env)
    assert bad.returncode == 2 and "no intrinsics head" in bad.stderr


def test_demo_cache_key_follows_the_recipe_and_seed(monkeypatch):
    from robustbench_sfm.training import demo_zoo, recipes

    key = demo_zoo.demo_key("monodepth2")
    assert demo_zoo.demo_key("monodepth2", seed=1) != key and demo_zoo.demo_key("cc_k") != key
    monkeypatch.setattr(recipes, "DEMO_STEPS", 7)
    assert demo_zoo.demo_key("monodepth2") != key


def test_trains_on_kitti_ddad_and_folder_specs(tmp_path):
    """The real-data loaders feed the trainer through their --data specs."""
    import json

    import test_data_ddad_folder as DD
    import test_data_kitti as KT

    kitti = KT.write_kitti(tmp_path / "kitti", KT.POINTS)
    split = tmp_path / "train_files.txt"
    split.write_text(f"{KT.DATE}/{KT.DRIVE} 1 l\n{KT.DATE}/{KT.DRIVE} 1 r\n")
    ddad = tmp_path / "ddad"
    files = [DD.write_scene(ddad, "000001", DD.POINTS)]
    (ddad / "ddad.json").write_text(json.dumps({"scene_splits": {"0": {"filenames": files}, "1": {"filenames": []}}}))
    folder = DD.write_folder(tmp_path / "folder")
    for spec, kw in ((f"kitti:{kitti}", {"split_file": str(split)}), (f"ddad:{ddad}", {}), (f"folder:{folder}", {})):
        r = train("monodepth2", data=spec, out=str(tmp_path / "m.safetensors"), steps=1, batch_size=1,
                  progress=False, **kw)
        assert r.steps == 1 and torch.isfinite(torch.tensor(r.final_loss)), spec


# ----------------------------------------------------------------- the parts of train(), step by step
def test_resolve_recipe_checks_every_input_first():
    from robustbench_sfm.training.trainer import resolve_recipe

    name, recipe, config, learn_k = resolve_recipe("tt", "demo")
    assert name == "tt_deit" and recipe.preset == "demo" and config["size"] == "demo" and not learn_k
    assert resolve_recipe("tt_deit_k", "demo")[3] and not resolve_recipe("tt_deit_k", "demo", intrinsics="given")[3]
    assert resolve_recipe("monodepth2", "demo", batch_size=2)[1].batch_size == 2
    with pytest.raises(InputError, match="no intrinsics head"):
        resolve_recipe("monodepth2", "demo", intrinsics="learned")
    with pytest.raises(InputError, match="intrinsics: expected"):
        resolve_recipe("monodepth2", "demo", intrinsics="sometimes")
    with pytest.raises(InputError, match="preset"):
        resolve_recipe("monodepth2", "fast")


def test_step_budget_explicit_steps_win_over_epochs_over_the_preset():
    from robustbench_sfm.training.trainer import step_budget

    recipe = recipe_for(zoo_config("tt_deit_k", "demo"), "demo")
    b = step_budget(recipe, n_samples=40)  # batch 4: 10 steps per epoch; the demo preset's own budget
    assert (b.total, b.steps_per_epoch) == (recipe.steps, 10)
    assert b.decay_step == round(recipe.decay_at * recipe.steps)
    assert b.k_from_step == recipe.steps - recipe.k_learn_steps
    assert step_budget(recipe, 40, epochs=3).total == 30 and step_budget(recipe, 40, steps=7, epochs=3).total == 7
    assert step_budget(recipe, 40, steps=100).k_from_step == 0  # shorter than the K schedule: learns K throughout


def test_build_model_starts_from_the_seed_and_the_recipe_priors():
    from robustbench_sfm.training.trainer import build_model, resolve_recipe

    name, recipe, config, _ = resolve_recipe("tt_deit_k", "demo")
    a, b = build_model(config, recipe, seed=3), build_model(config, recipe, seed=3)
    c = build_model(config, recipe, seed=4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa) and not all(torch.equal(sa[k], sc[k]) for k in sa)
    x = torch.rand(1, 3, *config["input_size"])
    K = a.intrinsics(x, x)[0]
    assert torch.isclose(K[0, 0], torch.tensor(recipe.k_init_focal * config["input_size"][1]), rtol=1e-4)


def test_resume_state_refuses_a_state_of_another_model(data, tmp_path):
    from robustbench_sfm.training.trainer import resume_state

    out = tmp_path / "m.safetensors"
    run(data, out, steps=1)
    state = out.with_name(out.name + ".train.pt")
    model = rb.create_model("monodepth2")
    optims = [torch.optim.Adam(model.depth_net.parameters()), torch.optim.Adam(model.pose_net.parameters())]
    step, history = resume_state(model, optims, out, state, "monodepth2")
    assert step == 1 and len(history) == 1 and model.checkpoint_sha256
    with pytest.raises(CheckpointError, match="training state of 'monodepth2', not 'cc'"):
        resume_state(model, optims, out, state, "cc")
    with pytest.raises(InputError, match="training state"):
        resume_state(model, optims, out, tmp_path / "nothing.train.pt", "monodepth2")
