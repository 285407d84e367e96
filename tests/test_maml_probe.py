"""tools/maml_probe.py: the size of MAML's inner step in training and online (smoke models)."""

import json

import pytest


def test_kl_and_prob_of_a_policy_against_itself_is_zero_and_against_a_shift_matches_numpy(tool):
    import numpy as np
    import torch

    from colalib.learn.nets import Actor
    from colalib.learn.temperature import sharpen

    mod = tool("maml_probe")
    torch.manual_seed(0)
    actor = Actor().eval()
    x = torch.randint(0, 255, (3, 6, 84, 84), dtype=torch.uint8)
    actions = torch.tensor([0, 5, 17])
    kl, p_a, p_b = mod.kl_and_prob(actor, actor, x, actions)
    assert torch.allclose(kl, torch.zeros(3), atol=1e-6) and torch.equal(p_a, p_b)
    sharp = sharpen(actor, 0.5)
    kl, p_a, p_b = mod.kl_and_prob(sharp, actor, x, actions)
    with torch.no_grad():
        logits = actor(x).double().numpy()
    p = np.exp(2 * logits) / np.exp(2 * logits).sum(1, keepdims=True)
    q = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    np.testing.assert_allclose(kl.numpy(), (p * np.log(p / q)).sum(1), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(p_a.numpy(), p[np.arange(3), actions.numpy()], rtol=1e-5)


def test_probe_records_every_training_inner_step_and_each_online_episode(tool, tmp_path, smoke_run):
    from colalib.learn import maml
    from colalib.pipeline.config import get_preset
    from colalib.pipeline.seeding import cola_seeds, cola_validation_seeds

    mod = tool("maml_probe")
    inner = maml.adapt
    assert mod.main(["--preset", "smoke", "--episodes", "1", "--updates", "1", "--out", str(tmp_path)]) == 0
    assert maml.adapt is inner  # the recording wrapper is removed again
    out = json.loads((tmp_path / "maml_step_smoke.json").read_text())
    preset = get_preset("smoke")
    # one update: one inner step per mode of Z on its support half (n_step / 2 steps x the mode's envs)
    assert [r["batch"] for r in out["training"]] == [8, 8]
    for r in out["training"] + out["online"]:
        assert r["kl_median"] >= -1e-6 and r["kl_mean"] >= -1e-6
    (episode,) = out["online"]
    assert episode["seed"] == cola_validation_seeds(preset, 1)[0] and episode["seed"] not in cola_seeds(preset)
    assert 0 <= episode["repeat_rate"] <= 1 and 0 <= episode["p_repeat_adapted"] <= 1
    assert out["K"] == preset.cola_K and out["provenance"]["preset"] == "smoke"
    with pytest.raises(SystemExit, match="must be >= 1"):
        mod.main(["--preset", "smoke", "--episodes", "0", "--out", str(tmp_path)])
