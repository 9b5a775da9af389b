"""`reproduce --train`: shipped models retrained by the commands recorded in their infos, into a folder of the run."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path
from typing import TextIO

from distpatrol.errors import InputError
from distpatrol.importance.vae_train import CHECKPOINT
from distpatrol.pretrained import PREFIX, pretrained_info

#: Options whose value is an output folder: a retrained model writes it under its own folder instead.
OUTPUT_OPTIONS = ("-o", "--out")
#: The override through which a policy names the VAE-UNet it trained with.
WEIGHTS_KEY = "env.estimator_weights="


def retrain(vaes: list[str], policies: list[str], out: Path, log: TextIO | None = None) -> dict[str, str]:
    """Spec -> the retrained weights (a VAE-UNet's file, a policy's run folder), the VAE-UNets first.

    Each model's recorded steps run as they were, except that every output folder moves under `out`/NAME, a later
    argument naming an old output or a path in it (bare or as an override's value) names the new one, and a policy
    trained with a retrained VAE-UNet takes the new one.
    """
    trained: dict[str, str] = {}
    for kind, specs in (("vae", vaes), ("policy", policies)):
        for spec in specs:
            name = spec[len(PREFIX):]
            steps = recorded_steps(spec, pretrained_info(spec, kind)["command"])
            folder, moved = Path(out) / name, {}
            for step in steps:
                argv = _moved(step, folder, moved, trained)
                _run(name, argv, log or sys.stderr)
            last = moved[_output(steps[-1])]
            trained[spec] = str(Path(last) / CHECKPOINT) if kind == "vae" else last
    return trained


def recorded_steps(spec: str, command: str) -> list[list[str]]:
    """The `distpatrol` invocations (arguments after the program) joined by && in a recorded command."""
    steps = [shlex.split(part) for part in command.split(" && ")]
    if not all(step and step[0] == "distpatrol" and _output(step[1:]) for step in steps):
        raise InputError(f"--train: {spec}: its recorded command is not distpatrol steps that each write an output "
                         f"folder: {command!r}")
    return [step[1:] for step in steps]


def _run(name: str, argv: list[str], log: TextIO) -> None:
    """One step in a child process, its output passed on to `log` line by line; InputError when it fails."""
    print(f"[retrain] {name}: distpatrol {shlex.join(argv)}", file=log, flush=True)
    with subprocess.Popen([sys.executable, "-m", "distpatrol", *argv], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True) as child:
        for line in child.stdout:
            print(line, end="", file=log, flush=True)
    if child.returncode != 0:
        raise InputError(f"--train: {name}: `distpatrol {shlex.join(argv)}` exited with {child.returncode}")


def _output(argv: list[str]) -> str | None:
    """The output folder an invocation names, if any."""
    for option, value in zip(argv, argv[1:]):
        if option in OUTPUT_OPTIONS:
            return value
    return None


def _moved(argv: list[str], folder: Path, moved: dict[str, str], trained: dict[str, str]) -> list[str]:
    """`argv` writing under `folder`: outputs recorded in `moved` (old -> new), earlier outputs and retrained weights swapped in."""
    new = []
    for i, word in enumerate(argv):
        if i and argv[i - 1] in OUTPUT_OPTIONS:
            moved[word] = str(folder / Path(word).name)
            word = moved[word]
        elif word.startswith(WEIGHTS_KEY) and word[len(WEIGHTS_KEY):] in trained:
            word = WEIGHTS_KEY + trained[word[len(WEIGHTS_KEY):]]
        else:  # a path in an earlier output, bare or as an override's value (agent.init_weights=runs/a/checkpoints/final)
            key, eq, value = word.rpartition("=")
            word = key + eq + _inside_moved(value, moved)
        new.append(word)
    return new


def _inside_moved(path: str, moved: dict[str, str]) -> str:
    """`path` in the new folder of the earlier output it lies in (the output itself or below it); else unchanged."""
    for old, new in moved.items():
        if path == old or path.startswith(old.rstrip("/") + "/"):
            return new + path[len(old):]
    return path
