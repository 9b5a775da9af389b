"""The VAE-UNet: shapes on odd maps, range and land, prior sampling, and the estimator's bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from distpatrol.maps import random_lake
from distpatrol.models.registry import estimator_options, make_estimator
from distpatrol.models.vae_unet import WIDTHS, Gaussian, VAEUNet, VAEUNetEstimator


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_estimator_output_on_a_57_by_60_lake():
    torch.manual_seed(0)
    lake = random_lake(0, (57, 60))
    est = make_estimator("vae_unet", lake.mask, 3, model=VAEUNet(width=4))
    cells = lake.water_cells[:5]
    est.update(np.tile(cells[:, 0], (3, 1)), np.tile(cells[:, 1], (3, 1)), np.full((3, 5), 0.7), np.ones((3, 5), bool))
    out = est.predict()
    assert isinstance(est, VAEUNetEstimator)
    assert out.shape == (3, 57, 60) and out.dtype == np.float32
    assert out.min() >= 0.0 and out.max() <= 1.0 and out[:, lake.mask].min() > 0.0
    assert np.all(out[:, ~lake.mask] == 0.0)


@pytest.mark.parametrize("shape", [(17, 23), (32, 48), (57, 60)])
def test_any_map_size_is_padded_and_cropped_back(shape):
    net = VAEUNet(width=4)
    obs, truth = torch.rand(2, 2, *shape), torch.rand(2, *shape)
    assert net.features(obs).shape == (2, 4, *shape)
    out = net(obs, truth)
    assert out.prediction.shape == (2, *shape)
    assert out.prior.mu.shape == out.posterior.logvar.shape == (2, 4)


def test_paper_width_matches_the_authors_parameter_count():
    net = VAEUNet(width=WIDTHS["paper"])
    unet = sum(p.numel() for n, p in net.named_parameters() if not n.startswith(("prior_net", "posterior_net")))
    assert unet == pytest.approx(7.76e6, rel=0.005)  # spec §4.4: about 7.76 M for the UNet


def test_posterior_sees_the_ground_truth_and_the_prior_does_not():
    torch.manual_seed(1)
    net = VAEUNet(width=4).eval()
    obs = torch.rand(2, 2, 20, 24)
    a, b = net.posterior(obs, torch.zeros(2, 20, 24)), net.posterior(obs, torch.ones(2, 20, 24))
    assert not torch.allclose(a.mu, b.mu)
    prior_a, prior_b = net(obs, torch.zeros(2, 20, 24)).prior, net(obs, torch.ones(2, 20, 24)).prior
    torch.testing.assert_close(prior_a.mu, prior_b.mu)


def test_noise_has_the_per_channel_mean_and_std():
    g = Gaussian(torch.tensor([[0.5, -1.0]]), torch.tensor([[float(np.log(0.04)), 0.0]]))
    z = g.sample(300, 300, torch.Generator().manual_seed(0))
    torch.testing.assert_close(z.mean(dim=(0, 2, 3)), torch.tensor([0.5, -1.0]), atol=0.01, rtol=0)
    torch.testing.assert_close(z.std(dim=(0, 2, 3)), torch.tensor([0.2, 1.0]), atol=0.01, rtol=0)


def test_imagine_draws_as_the_head_of_full_prior_samples_does():
    torch.manual_seed(3)
    net = VAEUNet(width=4).eval()
    obs = torch.rand(2, 2, 16, 16)
    # A prior far from N(0, 1), with channels of different spread, and head weights of both signs.
    mu = torch.tensor([[1.5, -0.5, 0.2, 0.8], [-1.0, 0.3, 0.0, 0.5]])
    logvar = torch.log(torch.tensor([[0.25, 1.0, 4.0, 0.5], [1.0, 0.1, 2.0, 0.3]]))
    net.prior = lambda _: Gaussian(mu, logvar)
    with torch.inference_mode():
        net.head.weight.copy_(torch.tensor([0.9, -0.6, 0.4, 0.3]).view(1, 4, 1, 1))
        feats = net.features(obs)
        full = torch.stack([net._head(feats + Gaussian(mu, logvar).sample(16, 16), None) for _ in range(4000)])
        mean = net.imagine(obs, samples=4000, generator=torch.Generator().manual_seed(0))
        one = net.imagine(obs, samples=1, generator=torch.Generator().manual_seed(0))
    gap = (mean - full.mean(0)).abs()  # sampling error ~0.005 a pixel
    assert gap.mean() < 0.008 and gap.max() < 0.03, (float(gap.mean()), float(gap.max()))
    assert (one - mean).abs().mean() > 0.05  # one draw is a draw, not the mean

def test_estimator_keeps_latest_samples_and_visit_mask_and_reset_forgets():
    mask = np.ones((16, 16), bool)
    mask[0, :] = False
    est = VAEUNetEstimator(VAEUNet(width=4), mask, 2)
    est.update(np.array([[3, 3, 0], [5, 5, 5]]), np.array([[4, 4, 2], [6, 6, 6]]),
               np.array([[0.9, 0.2, 0.5], [0.1, 0.3, 0.4]]), np.array([[True, True, True], [True, False, True]]))
    obs = est.observation()
    assert obs.shape == (2, 2, 16, 16) and obs.dtype == np.float32
    assert obs[0, 1, 3, 4] == np.float32(0.2) and obs[1, 1, 5, 6] == np.float32(0.4)  # the latest wins
    assert obs[0, 0].sum() == 1.0 and obs[0, 0, 0, 2] == 0.0  # the land sample (0, 2) is ignored
    est.reset(np.array([1]))
    obs = est.observation()
    assert obs[1].max() == 0.0 and obs[0, 0, 3, 4] == 1.0


def test_predict_is_cached_seeded_and_restores_the_training_mode():
    lake = random_lake(1, (20, 20))
    net = VAEUNet(width=4)
    est_a, est_b = VAEUNetEstimator(net, lake.mask, 1, seed=5), VAEUNetEstimator(net, lake.mask, 1, seed=5)
    cell = lake.water_cells[:1]
    for est in (est_a, est_b):
        est.update(cell[None, :, 0], cell[None, :, 1], np.array([[0.8]]), np.ones((1, 1), bool))
    first = est_a.predict()
    assert est_a.predict() is first and net.training  # the second call reuses the map; mode restored
    np.testing.assert_array_equal(first, est_b.predict())  # same seed, same draw
    est_a.update(cell[None, :, 0], cell[None, :, 1], np.array([[0.8]]), np.ones((1, 1), bool))
    assert not np.array_equal(est_a.predict(), first)  # a new update draws new noise


def test_kept_measurements_replace_the_network_at_measured_cells_only():
    lake = random_lake(2, (20, 20))
    net = VAEUNet(width=4)
    network, kept = (VAEUNetEstimator(net, lake.mask, 2, samples=4, keep_measured=k, seed=1) for k in (False, True))
    cells = lake.water_cells[:3]
    for est in (network, kept):
        est.update(np.tile(cells[:, 0], (2, 1)), np.tile(cells[:, 1], (2, 1)), np.array([[0.9, 0.1, 0.4]] * 2),
                   np.array([[True, True, True], [True, False, False]]))
    a, b = network.predict(), kept.predict()
    measured = kept.visited
    assert measured.sum() == 4
    np.testing.assert_array_equal(b[measured], np.array([0.9, 0.1, 0.4, 0.9], np.float32))
    np.testing.assert_array_equal(b[~measured], a[~measured])  # the same draws elsewhere
    assert not np.allclose(a[measured], b[measured])


@pytest.mark.parametrize(("dynamic", "noise", "kept"), [(False, 0.0, True), (True, 0.0, False), (False, 0.05, False)])
def test_measurements_are_kept_where_exact_on_static_ground_truths_only(dynamic, noise, kept):
    from distpatrol.config.schema import EnvConfig

    assert estimator_options(EnvConfig(dynamic=dynamic, measurement_noise=noise))["vae_keep_measured"] is kept
    assert estimator_options(EnvConfig(dynamic=False, vae_keep_measured=False))["vae_keep_measured"] is False


def test_registry_needs_a_model_for_vae():
    with pytest.raises(ValueError, match="model="):
        make_estimator("vae_unet", np.ones((4, 4), bool), 1)
