"""Robust training (training/robust.py): corruption augmentation and
adversarial training change what the networks read and never the frames the
photometric loss compares; each draw is seeded; the recipe is recorded in
the checkpoint and so on every card of the model."""
import numpy as np
import pytest
import torch
from conftest import run_cli

import corruptions
import robustbench_sfm as rb
from robustbench_sfm.data.sample import collate_samples
from robustbench_sfm.errors import InputError
from robustbench_sfm.models.checkpoints import read_checkpoint
from robustbench_sfm.models.sfm import SfMModel
from robustbench_sfm.models.zoo import zoo_config
from robustbench_sfm.training import recipe_for, train
from robustbench_sfm.training import trainer as T
from robustbench_sfm.training.recipes import AdversarialTraining, CorruptionAugment, corruption_augment
from robustbench_sfm.training.robust import adversarial_input, corrupt_inputs


@pytest.fixture
def data(tiny_train_val):
    return tiny_train_val


def frames(n=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [(torch.rand(n, 3, 32, 48, generator=g) * 255).round() / 255 for _ in range(3)]


def as_uint8(t):
    return (t.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)


def test_a_corruption_is_the_library_s_at_one_severity_for_every_frame_of_a_sample():
    fr = frames()
    out = corrupt_inputs(fr, CorruptionAugment(("contrast",), p=1.0, severities=(3, 3)), np.random.default_rng(0))
    for f in range(3):
        for b in range(4):  # contrast draws nothing: the frame is exactly the library's output
            assert np.array_equal(as_uint8(out[f][b]), corruptions.corrupt(as_uint8(fr[f][b]), "contrast", 3))
    assert all(torch.equal(a, b) for a, b in zip(fr, frames(), strict=True))  # the inputs are left alone


def test_the_probability_and_the_seed_decide_which_samples_are_corrupted():
    fr = frames(n=200)
    aug = CorruptionAugment(("gaussian_noise",), p=0.5)
    out = corrupt_inputs(fr, aug, np.random.default_rng(1))
    changed = [not torch.equal(out[0][b], fr[0][b]) for b in range(200)]
    assert 70 < sum(changed) < 130  # Binomial(200, 0.5): outside this with probability < 1e-4
    # a corrupted sample has every frame corrupted, each frame with noise of its own
    b = changed.index(True)
    assert not torch.equal(out[1][b], fr[1][b]) and not torch.equal(out[1][b] - fr[1][b], out[0][b] - fr[0][b])
    again = corrupt_inputs(fr, aug, np.random.default_rng(1))
    assert all(torch.equal(x, y) for x, y in zip(out, again, strict=True))


def test_augmix_mixes_corruption_chains_with_the_clean_input():
    fr = frames(n=2)
    aug = CorruptionAugment(("defocus_blur", "contrast", "gaussian_noise"), p=1.0, augmix=True)
    out = corrupt_inputs(fr, aug, np.random.default_rng(2))
    assert all(float(o.min()) >= 0 and float(o.max()) <= 1 for o in out)
    assert not torch.equal(out[0], fr[0])


def test_augment_specs_name_families_or_corruptions_and_refuse_the_rest():
    assert corruption_augment("noise").names == ("gaussian_noise", "shot_noise", "impulse_noise")
    assert corruption_augment("fog,blur").names == ("fog", "defocus_blur", "glass_blur", "motion_blur", "zoom_blur")
    for bad, kw in (("fgo", {}), ("fog", {"severities": (0, 3)}), ("fog", {"p": 0.0})):
        with pytest.raises(InputError, match="--augment"):
            corruption_augment(bad, **kw)
    with pytest.raises(InputError, match="--adversarial-eps"):
        AdversarialTraining(0.0)


def test_adversarial_inputs_stay_in_the_ball_raise_the_loss_and_touch_no_parameter():
    net = torch.nn.Conv2d(3, 1, 3, padding=1)
    x = torch.rand(3, 3, 16, 16)

    def loss(z):
        return ((net(z) - 0.5) ** 2).flatten(1).mean(1)

    adv = adversarial_input(x, loss, AdversarialTraining(8.0, steps=3), torch.Generator().manual_seed(0))
    assert float((adv - x).abs().max()) <= 8 / 255 + 1e-6 and float(adv.min()) >= 0 and float(adv.max()) <= 1
    assert (loss(adv) > loss(x)).all()
    assert all(p.grad is None for p in net.parameters())


def test_the_loss_compares_the_clean_frames_whatever_the_networks_read(data, monkeypatch):
    train_set, _ = data
    model = SfMModel(zoo_config("monodepth2", "demo"))
    model.train()
    batch = collate_samples([train_set[i] for i in (1, 2)])
    seen = {}

    def spy(target, sources, disps, poses, K, **kw):
        seen.setdefault("targets", []).append(target)
        seen.setdefault("sources", []).append(sources)
        return real(target, sources, disps, poses, K, **kw)

    real = T.appearance_loss
    monkeypatch.setattr(T, "appearance_loss", spy)
    base = recipe_for(zoo_config("monodepth2", "demo"), "demo")
    recipe = base.with_(augment=CorruptionAugment(("gaussian_noise",), p=1.0),
                        adversarial=AdversarialTraining(4.0, steps=1))
    net_target, _ = T.network_inputs(batch, recipe, torch.Generator().manual_seed(0))
    assert not torch.allclose(net_target, batch["image"])  # the networks read corrupted frames ...
    T.train_step(model, batch, recipe, torch.Generator().manual_seed(0), False)
    assert len(seen["targets"]) == 2  # the attack's step and the training step
    for target, sources in zip(seen["targets"], seen["sources"], strict=True):  # ... the loss the clean ones
        assert torch.equal(target, batch["image"]) and torch.equal(sources[1], batch["context"][1])
    assert model.depth_net.training and model.pose_net.training  # the attack ran in eval mode, then gave them back


def test_a_robust_recipe_is_recorded_in_the_checkpoint_and_on_the_card(data, tmp_path):
    train_set, val_set = data
    aug = CorruptionAugment(("gaussian_noise", "shot_noise"), p=0.5, severities=(1, 3))
    out = tmp_path / "noise.safetensors"
    train("monodepth2", out=str(out), steps=2, batch_size=2, dataset=train_set, val_dataset=val_set,
          progress=False, augment=aug)
    recorded = read_checkpoint(str(out))["config"]["training"]
    assert recorded == {"augment": {"names": ["gaussian_noise", "shot_noise"], "p": 0.5, "severities": [1, 3],
                                    "augmix": False, "width": 3}}
    adapter = rb.create_model("monodepth2", checkpoint=str(out))
    assert adapter.config()["training"] == recorded  # the card's model.config says how it was trained
    plain = tmp_path / "plain.safetensors"
    train("monodepth2", out=str(plain), steps=2, batch_size=2, dataset=train_set, val_dataset=val_set,
          progress=False)
    assert "training" not in read_checkpoint(str(plain))["config"]
    assert "training" not in rb.create_model("monodepth2", checkpoint=str(plain)).config()


def test_the_demo_key_of_a_plain_recipe_is_unchanged_by_the_robust_fields():
    from robustbench_sfm.training.demo_zoo import SHIPPED, demo_key

    assert {n: demo_key(n) for n in SHIPPED} == {n: e.demo_key for n, e in SHIPPED.items()}


def test_cli_train_takes_the_robust_flags_and_names_a_bad_one(tmp_path, rbsfm_env):
    r = run_cli(["train", "--model", "monodepth2", "--augment", "fgo", "--steps", "1"], env=rbsfm_env)
    assert r.returncode == 2 and "unknown corruption 'fgo'" in r.stderr
    r = run_cli(["train", "--model", "monodepth2", "--augment", "noise", "--augment-severities", "x",
                 "--steps", "1"], env=rbsfm_env)
    assert r.returncode == 2 and "--augment-severities: expected LO-HI" in r.stderr


def test_the_known_answer_models_are_monodepth2_with_a_robust_recipe_or_a_fixed_blur():
    from robustbench_sfm.digests import weights_sha256
    from robustbench_sfm.models.zoo import KNOWN_ANSWERS
    from robustbench_sfm.training.demo_zoo import _demo_recipe, demo_checkpoint, demo_key

    twin_config, twin_recipe = _demo_recipe("monodepth2")
    for name, (twin, resists, _) in KNOWN_ANSWERS.items():
        config, recipe = _demo_recipe(name)
        assert twin == "monodepth2" and resists in ("noise", "blur", "attacks")
        assert config["depth"] == twin_config["depth"] and config["pose"] == twin_config["pose"]
        assert recipe.steps == twin_recipe.steps and recipe.depth_optim == twin_recipe.depth_optim
        assert demo_key(name) != demo_key(twin)
    assert _demo_recipe("monodepth2_noise_aug")[1].augment.names == corruptions.GROUPS["noise"]
    assert _demo_recipe("monodepth2_blur_aug")[1].augment.names == corruptions.GROUPS["blur"]
    assert _demo_recipe("monodepth2_adv4")[1].adversarial == AdversarialTraining(4.0, steps=1)
    # the constructed one: the twin's own weights behind a Gaussian blur, identified apart from the twin
    assert demo_checkpoint("monodepth2_prefilter", train=False) == demo_checkpoint("monodepth2", train=False)
    a = rb.create_model("monodepth2_prefilter", checkpoint=str(demo_checkpoint("monodepth2", train=False)))
    b = rb.create_model("monodepth2", checkpoint=str(demo_checkpoint("monodepth2", train=False)))
    assert weights_sha256(a.modules())[0] != weights_sha256(b.modules())[0]
    x = torch.rand(2, 3, 96, 320, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        assert torch.allclose(a.depth(x), b.depth(a.input_filter(x)))
        assert not torch.allclose(a.depth(x), b.depth(x))
        k = a.input_filter.kernel.flatten()
        assert float(k.sum()) == pytest.approx(1.0) and torch.allclose(k, k.flip(0))  # a normalised, symmetric blur
        flat = torch.full((1, 3, 96, 320), 0.3)
        assert torch.allclose(a.input_filter(flat), flat)  # a constant image is unchanged (replicate padding)
