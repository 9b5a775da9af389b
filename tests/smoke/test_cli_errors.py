"""Every bad input to evaluate is one line naming the file, key or value, exit code 2, and nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from distpatrol.cli import main

ROOT = Path(__file__).resolve().parents[2]
SMOKE = str(ROOT / "configs" / "smoke.yaml")


def _policy(folder: Path, shape=(5, 32, 32), sealed=True) -> Path:
    """An untrained fast-preset policy for `shape` planes, as a sealed checkpoint folder (or a bare file)."""
    from distpatrol.agents.dqn.networks import DuelingQNetwork
    from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
    from distpatrol.sealed import write_sealed

    net = DuelingQNetwork(*shape, "fast")
    if not sealed:
        folder.mkdir(parents=True)
        return save_network(net, folder / POLICY_FILE, layout="paper")
    write_sealed(folder, lambda tmp: save_network(net, tmp / POLICY_FILE, layout="paper"))
    return folder / POLICY_FILE


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:-100])


def _evaluate(capsys, out: Path, *args: str) -> tuple[int, list[str]]:
    code = main(["evaluate", "--config", SMOKE, "--episodes", "1", "-o", str(out), *args])
    return code, capsys.readouterr().err.strip().splitlines()


def test_a_missing_policy_path(tmp_path, capsys):
    code, err = _evaluate(capsys, tmp_path / "out", "--policy", str(tmp_path / "nonexistent"), "--policy", "greedy")
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"distpatrol: error: unknown method '{tmp_path / 'nonexistent'}'")
    assert not (tmp_path / "out").exists()


def test_a_truncated_sealed_checkpoint(tmp_path, capsys):
    file = _policy(tmp_path / "run" / "checkpoints" / "final")
    _truncate(file)
    code, err = _evaluate(capsys, tmp_path / "out", "--policy", str(tmp_path / "run"))
    assert code == 2
    assert err == [f"distpatrol: error: {file}: its size or sha256 differs from the manifest (truncated or altered)"]
    assert not (tmp_path / "out").exists()


def test_a_truncated_bare_policy_file(tmp_path, capsys):
    file = _policy(tmp_path / "loose", sealed=False)
    _truncate(file)
    code, err = _evaluate(capsys, tmp_path / "out", "--policy", str(file))
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"distpatrol: error: {file}: not a safetensors file")
    assert not (tmp_path / "out").exists()


def test_a_policy_for_another_map_shape(tmp_path, capsys):
    _policy(tmp_path / "ck", shape=(5, 57, 60))
    code, err = _evaluate(capsys, tmp_path / "out", "--policy", str(tmp_path / "ck"))
    assert code == 2 and len(err) == 1
    assert "the network takes paper planes (5, 57, 60), but the environment makes paper planes (5, 32, 32)" in err[0]
    assert not (tmp_path / "out").exists()


def test_a_vae_for_another_map_shape(tmp_path, capsys):
    from distpatrol.models.vae_checkpoint import save_vae
    from distpatrol.models.vae_unet import VAEUNet

    vae = save_vae(VAEUNet(width=4), tmp_path / "vae.safetensors", info={"map_shape": [57, 60]})
    code, err = _evaluate(capsys, tmp_path / "out", "--policy", "greedy", "--estimator", "vae_unet", f"env.estimator_weights={vae}")
    assert code == 2
    assert err == [f"distpatrol: error: env.estimator_weights: {vae} was trained on [57, 60] maps, the lake 'random:7:32x32' is [32, 32]"]
    assert not (tmp_path / "out").exists()


def test_the_dynamic_algae_bloom_is_one_benchmark_name_everywhere(tmp_path, capsys):
    code, _ = _evaluate(capsys, tmp_path / "out", "--policy", "greedy", "--benchmark", "algae_bloom_dynamic")
    assert code == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (summary["benchmark"], summary["dynamic"]) == ("algae_bloom", True)


@pytest.mark.parametrize("spec", ["pretrained:nope", "pretrained:"])
def test_an_unknown_pretrained_model(tmp_path, capsys, spec):
    code, err = _evaluate(capsys, tmp_path / "out", "--policy", spec)
    assert code == 2 and len(err) == 1 and err[0].startswith(f"distpatrol: error: {spec}: no such pretrained model")
    assert not (tmp_path / "out").exists()


def test_render_episode_writes_a_gif_of_every_step(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "ep.gif"
    assert main(["render", "episode", "--config", SMOKE, "--policy", "greedy", "--seed", "3", "-o", str(out)]) == 0
    frames = int(capsys.readouterr().out.split()[0])
    with Image.open(out) as gif:
        assert gif.n_frames == frames > 1


def test_render_episode_refuses_other_formats(tmp_path, capsys):
    code = main(["render", "episode", "--config", SMOKE, "--policy", "greedy", "-o", str(tmp_path / "ep.mp4")])
    assert code == 2
    assert capsys.readouterr().err.strip() == f"distpatrol: error: -o {tmp_path / 'ep.mp4'}: episodes are written as GIF, give a .gif file"


def test_every_benchmark_option_takes_the_datasets_names():
    from distpatrol.cli import BENCHMARK_NAMES
    from distpatrol.importance.missions import BENCHMARKS

    assert set(BENCHMARK_NAMES) == set(BENCHMARKS)
