"""A worker's whole state mid-run (lakes, ground truths, estimators, RNGs, acting weights, online VAE) as arrays and JSON."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from distpatrol.actors.env_actor import EnvActor
from distpatrol.actors.worker import EnvWorker

#: Modules whose objects hold simulation state; the walk goes into them and nowhere else (configs and maps are fixed).
_STATEFUL = ("distpatrol.env.", "distpatrol.benchmarks.", "distpatrol.models.")
_SCALARS = (bool, int, float, str, type(None))


def capture_worker(worker: EnvWorker) -> tuple[dict[str, np.ndarray], dict]:
    """(arrays by dotted path, JSON values by dotted path): everything that decides the worker's next steps."""
    arrays: dict[str, np.ndarray] = {}
    values: dict = {}
    _walk(worker.env, "env", arrays, values, set())
    arrays |= _module_arrays(worker.policy.net, "net.")
    arrays["worker.lake_epsilon"] = worker.lake_epsilon.copy()
    arrays["policy.epsilon"] = worker.policy.epsilon.copy()
    values |= {
        "config": _config(worker),
        "worker.seq": worker.seq, "worker.episodes_started": worker.episodes_started,
        "policy.version": worker.policy.version, "policy.rng": worker.policy.rng.bit_generator.state,
    }
    return arrays, values


def restore_worker(worker: EnvWorker, arrays: dict[str, np.ndarray], values: dict) -> None:
    """Put a worker built from the same config back in the state `capture_worker` took.

    Raises:
        ValueError: naming the first saved path this worker has no place for (saved by another config).
    """
    mine = _config(worker)
    for key, value in mine.items():
        if values["config"].get(key) != value:
            raise ValueError(f"worker state: saved with env.{key} = {values['config'].get(key)!r}, this worker has {value!r}")
    _load_module(worker.policy.net, arrays, "net.", "the acting network")
    worker.lake_epsilon[:] = arrays["worker.lake_epsilon"]
    worker.policy.epsilon[:] = arrays["policy.epsilon"]
    worker.seq, worker.episodes_started = values["worker.seq"], values["worker.episodes_started"]
    worker.policy.version = values["policy.version"]
    worker.policy.rng.bit_generator.state = values["policy.rng"]
    lists: dict[str, dict[int, np.ndarray]] = {}
    for at, saved in arrays.items():
        if at.startswith("env."):
            base, _, index = at.partition("#")
            if index:
                lists.setdefault(base, {})[int(index)] = saved
            else:
                owner, name = _owner(worker.env, base)
                current = getattr(owner, name, None)
                if isinstance(current, torch.Generator):
                    current.set_state(torch.from_numpy(saved.copy()))
                elif isinstance(current, np.ndarray) and current.shape == saved.shape and current.dtype == saved.dtype \
                        and current.flags.writeable:
                    current[...] = saved  # in place: views of it stay valid
                else:
                    object.__setattr__(owner, name, saved.copy())
    for base, items in lists.items():
        owner, name = _owner(worker.env, base)
        kind = tuple if isinstance(getattr(owner, name, None), tuple) else list
        object.__setattr__(owner, name, kind(items[i].copy() for i in range(len(items))))
    for at, saved in values.items():
        if at.startswith("env."):
            owner, name = _owner(worker.env, at)
            object.__setattr__(owner, name, _value(getattr(owner, name, None), saved))


def capture_actor(actor: EnvActor) -> tuple[dict[str, np.ndarray], dict]:
    """`capture_worker` of the actor's worker, with its step count and, with online VAE training, the VAE weights in use.

    The newest weights received (Q-network and VAE) are loaded first: its next step would load them before acting anyway.
    """
    actor.apply_weights()
    arrays, values = capture_worker(actor.worker)
    values["actor.env_steps"] = actor.env_steps
    if actor.vae is not None:
        actor.vae.apply_weights()
        arrays |= _module_arrays(actor.vae.estimator.model, "vae.")
        values |= {"vae.version": actor.vae.version, "vae.examples_sent": actor.vae.examples_sent,
                   "vae.weights_applied": actor.vae.weights_applied}
    return arrays, values


def restore_actor(actor: EnvActor, arrays: dict[str, np.ndarray], values: dict) -> None:
    """Put an actor built from the same config back in the state `capture_actor` took.

    A state saved without the VAE part (before it was kept) leaves the estimator's weights those of env.estimator_weights.

    Raises:
        ValueError: as `restore_worker`, or naming the VAE-UNet if its saved weights do not fit.
    """
    restore_worker(actor.worker, arrays, values)
    actor.env_steps = values.get("actor.env_steps", actor.env_steps)
    if actor.vae is not None and "vae.version" in values:
        _load_module(actor.vae.estimator.model, arrays, "vae.", "the VAE-UNet estimator")
        actor.vae.version = values["vae.version"]
        actor.vae.examples_sent, actor.vae.weights_applied = values["vae.examples_sent"], values["vae.weights_applied"]


def _module_arrays(module: torch.nn.Module, prefix: str) -> dict[str, np.ndarray]:
    """The module's state dict as numpy copies, each name after `prefix`."""
    return {f"{prefix}{name}": tensor.detach().cpu().numpy().copy() for name, tensor in module.state_dict().items()}


def _load_module(module: torch.nn.Module, arrays: dict[str, np.ndarray], prefix: str, what: str) -> None:
    """Load the arrays named `prefix` + parameter into `module` (strict); ValueError naming `what` if they do not fit."""
    try:
        module.load_state_dict({k[len(prefix):]: torch.from_numpy(v.copy()) for k, v in arrays.items() if k.startswith(prefix)})
    except RuntimeError as error:
        raise ValueError(f"worker state: {what} does not fit ({error})") from None


def _config(worker: EnvWorker) -> dict:
    """The worker's env section as JSON values (a state fits only a worker of the same one)."""
    return json.loads(json.dumps(dataclasses.asdict(worker.env.cfg), default=str))


def _owner(env, path: str):
    """The object holding the attribute `path` ("env.a.b": env.a and "b")."""
    *parents, name = path.split(".")[1:]
    obj = env
    for part in parents:
        if not hasattr(obj, part):
            raise ValueError(f"worker state: {path} has no place in this worker (saved by another config)")
        obj = getattr(obj, part)
    return obj, name


def _value(current, saved):
    """What a saved JSON value restores: generators get their state back, numpy scalars their type."""
    if isinstance(saved, dict) and "bit_generator" in saved:
        rng = current if isinstance(current, np.random.Generator) else np.random.default_rng()
        rng.bit_generator.state = saved
        return rng
    if isinstance(saved, list) and saved and all(isinstance(s, dict) and "bit_generator" in s for s in saved):
        return [_value(None, s) for s in saved]
    return type(current)(saved) if isinstance(current, np.generic) else saved


def _stateful(value) -> bool:
    return type(value).__module__.startswith(_STATEFUL) and hasattr(value, "__dict__")


def _walk(obj, path: str, arrays: dict, values: dict, seen: set) -> None:
    """Collect the arrays, generator states and scalars of `obj` and of the stateful objects it holds."""
    if id(obj) in seen:
        return
    seen.add(id(obj))
    for name, value in vars(obj).items():
        at = f"{path}.{name}"
        if isinstance(value, np.ndarray):
            arrays[at] = value.copy()
        elif isinstance(value, np.random.Generator):
            values[at] = value.bit_generator.state
        elif isinstance(value, torch.Generator):
            arrays[at] = value.get_state().numpy().copy()
        elif isinstance(value, (*_SCALARS, np.generic)):
            values[at] = value.item() if isinstance(value, np.generic) else value
        elif isinstance(value, list | tuple) and value and all(isinstance(v, np.random.Generator) for v in value):
            values[at] = [v.bit_generator.state for v in value]
        elif isinstance(value, list | tuple) and value and all(isinstance(v, np.ndarray) for v in value):
            for i, v in enumerate(value):
                arrays[f"{at}#{i}"] = v.copy()
        elif _stateful(value):
            _walk(value, at, arrays, values, seen)
