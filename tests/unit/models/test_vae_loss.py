"""The VAE loss: the KL against numeric references, the water-only MSE, the perceptual extractors, training."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import integrate, stats

from distpatrol.maps import random_lake
from distpatrol.models.vae_loss import (
    VGG16_LAYOUT,
    FeatureExtractor,
    VAELoss,
    conv_stack,
    gaussian_kl,
    load_vgg16_features,
)
from distpatrol.models.vae_unet import Gaussian, VAEOutput, VAEUNet


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _gauss(mu, logvar):
    return Gaussian(torch.tensor([mu], dtype=torch.float64), torch.tensor([logvar], dtype=torch.float64))


def test_kl_is_zero_for_identical_gaussians_and_positive_otherwise():
    g = _gauss([0.3, -1.0], [0.5, -2.0])
    torch.testing.assert_close(gaussian_kl(g, g), torch.zeros(1, 2, dtype=torch.float64))
    assert (gaussian_kl(_gauss([0.3, -1.0], [0.0, -1.5]), g) > 0).all()
    assert (gaussian_kl(_gauss([0.0, -1.2], [0.5, -2.0]), g) > 0).all()


@pytest.mark.parametrize(("q", "p"), [((0.0, 0.0), (1.0, 0.0)), ((0.5, -1.0), (-0.2, 0.7)), ((2.0, 1.5), (1.0, -0.5))])
def test_kl_matches_numeric_integration(q, p):
    sq, sp = np.exp(0.5 * q[1]), np.exp(0.5 * p[1])

    def integrand(x):
        return stats.norm.pdf(x, q[0], sq) * (stats.norm.logpdf(x, q[0], sq) - stats.norm.logpdf(x, p[0], sp))

    ref, _ = integrate.quad(integrand, q[0] - 12 * sq, q[0] + 12 * sq)
    assert gaussian_kl(_gauss([q[0]], [q[1]]), _gauss([p[0]], [p[1]])).item() == pytest.approx(ref, rel=1e-6)


def test_kl_is_the_kl_of_the_noise_the_model_draws():
    """The sampler and the KL share one parameterisation (the authors' code mixes two)."""
    q, p = _gauss([0.4], [-1.0]), _gauss([0.0], [0.3])
    z = q.sample(400, 400, torch.Generator().manual_seed(0)).reshape(-1)

    def logpdf(g):
        return torch.distributions.Normal(g.mu[0, 0], torch.exp(0.5 * g.logvar[0, 0])).log_prob(z)

    monte_carlo = (logpdf(q) - logpdf(p)).mean().item()
    assert gaussian_kl(q, p).item() == pytest.approx(monte_carlo, rel=0.02)


def test_reconstruction_counts_water_only():
    mask = np.ones((8, 8), bool)
    mask[:, :2] = False
    loss = VAELoss(mask, perceptual="none")
    truth = torch.full((1, 8, 8), 0.5)
    pred = truth.clone()
    pred[:, :, :2] = 1.0  # wrong on land only
    g = _gauss([0.0], [0.0])
    terms = loss(VAEOutput(pred, g, g), truth)
    assert terms.recon.item() == 0.0 and terms.total.item() == 0.0 and loss.perceptual_name == "none"
    pred[:, 3, 3] = 0.9
    assert loss(VAEOutput(pred, g, g), truth).recon.item() == pytest.approx(0.16 / 48)


def test_weights_scale_each_term():
    truth = torch.rand(2, 16, 16)
    pred = torch.rand(2, 16, 16)
    out = VAEOutput(pred, _gauss([0.0], [0.0]), _gauss([1.0], [0.5]))
    plain = VAELoss(np.ones((16, 16), bool))(out, truth)
    weighted = VAELoss(np.ones((16, 16), bool), recon_weight=2.0, kl_weight=3.0, perceptual_weight=0.5)(out, truth)
    assert plain.perceptual.item() > 0
    expected = 2.0 * plain.recon + 3.0 * plain.kl + 0.5 * plain.perceptual
    torch.testing.assert_close(weighted.total, expected.to(weighted.total.dtype))


def test_random_conv_perceptual_is_fixed_zero_at_the_truth_and_frozen():
    truth = torch.rand(2, 20, 24)
    a, b = VAELoss(np.ones((20, 24), bool)), VAELoss(np.ones((20, 24), bool))
    assert a.perceptual_name == "random_conv"
    assert a.perceptual_loss(truth, truth).item() == 0.0
    shifted = truth.roll(3, dims=2)
    assert a.perceptual_loss(shifted, truth).item() == b.perceptual_loss(shifted, truth).item() > 0
    assert not any(p.requires_grad for p in a.extractor.parameters())


def _save_vgg16(path, **changes):
    torch.manual_seed(0)
    state = {f"features.{k}": v for k, v in conv_stack(VGG16_LAYOUT, 3).state_dict().items()}
    state["classifier.0.weight"] = torch.zeros(2, 2)  # a whole vgg16 state dict has these: ignored
    state.update(changes)
    torch.save(state, path)
    return state


def test_vgg16_loader_round_trips_a_saved_state_dict(tmp_path):
    state = _save_vgg16(tmp_path / "vgg16.pth")
    loaded = load_vgg16_features(tmp_path / "vgg16.pth").state_dict()
    assert len(loaded) == 26  # 13 convs, weight and bias
    for key, value in loaded.items():
        torch.testing.assert_close(value, state[f"features.{key}"], rtol=0, atol=0)
    extractor = FeatureExtractor.from_spec(f"vgg16:{tmp_path / 'vgg16.pth'}")
    assert extractor.name == f"vgg16:{tmp_path / 'vgg16.pth'}"
    assert [f.shape[1] for f in extractor(torch.rand(1, 20, 24))] == [128, 128, 256, 512]


def test_vgg16_loader_names_a_wrong_shaped_key(tmp_path):
    _save_vgg16(tmp_path / "bad.pth", **{"features.0.weight": torch.zeros(64, 1, 3, 3)})
    with pytest.raises(ValueError, match=r"features\.0\.weight has shape \(64, 1, 3, 3\), VGG16 needs \(64, 3, 3, 3\)"):
        load_vgg16_features(tmp_path / "bad.pth")


def test_vgg16_loader_names_missing_keys_and_rejects_other_files(tmp_path):
    state = _save_vgg16(tmp_path / "part.pth")
    del state["features.28.bias"]
    torch.save(state, tmp_path / "part.pth")
    with pytest.raises(ValueError, match=r"missing \['features\.28\.bias'\]"):
        load_vgg16_features(tmp_path / "part.pth")
    torch.save({"features.1.running_mean": torch.zeros(64)}, tmp_path / "bn.pth")
    with pytest.raises(ValueError, match="VGG16-BN"):
        load_vgg16_features(tmp_path / "bn.pth")
    torch.save(torch.zeros(3), tmp_path / "tensor.pth")
    with pytest.raises(TypeError, match="expected a VGG16 state dict"):
        load_vgg16_features(tmp_path / "tensor.pth")
    with pytest.raises(ValueError, match="unknown perceptual extractor"):
        VAELoss(np.ones((4, 4), bool), perceptual="vgg19")


def test_a_few_adam_steps_reduce_the_loss():
    torch.manual_seed(0)
    lake = random_lake(2, (16, 16))
    mask = torch.tensor(lake.mask)
    rr, cc = torch.meshgrid(torch.arange(16.0), torch.arange(16.0), indexing="ij")
    centres = torch.rand(8, 2, 1, 1) * 16
    truth = torch.exp(-((rr - centres[:, 0]) ** 2 + (cc - centres[:, 1]) ** 2) / 20.0) * mask
    visited = (torch.rand(8, 16, 16) < 0.2) & mask
    obs = torch.stack([visited.float(), truth * visited], dim=1)
    net = VAEUNet(width=4)
    loss = VAELoss(lake.mask)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    history = []
    for _ in range(25):
        terms = loss(net(obs, truth, mask), truth)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        history.append(terms.total.item())
    assert np.mean(history[-5:]) < 0.5 * history[0]
