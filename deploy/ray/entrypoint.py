#!/usr/bin/env python3
"""Run `distpatrol train` as a driver of the Ray cluster this process runs on.

One entrypoint for every way of reaching a cluster:

    ray submit deploy/ray/onprem.yaml deploy/ray/entrypoint.py -- --config configs/cluster.yaml
    ray job submit --address http://127.0.0.1:8265 -- \
        python ~/distpatrol/deploy/ray/entrypoint.py --config configs/cluster.yaml
    (KubeRay) entrypoint: python /home/ray/distpatrol/deploy/ray/entrypoint.py --config configs/cluster.yaml

Every argument goes on to `distpatrol train` (`--config`, `-o`, `--resume`, KEY=VALUE overrides)
except `--router`, which says how the roles on different nodes reach each other over Zenoh:

    --router auto            (default) open a Zenoh router in this process, listening on this
                             node's address, and run every role in client mode through it; the
                             router lives exactly as long as the run
    --router tcp/HOST:PORT   use a router that runs already (zenohd with deploy/zenoh/router.json5;
                             tls/HOST:PORT with mtls-acl.json5 and the transport.tls_* keys)
    --router none            peer mode: the replay service and the learner listen on the address
                             of whatever node Ray puts them on (transport.host=auto) and the
                             other roles dial what they report

Before the given overrides (which win) it puts `backend=ray ray.address=auto` and the transport
keys above. "This node's address" is DISTPATROL_NODE_IP when set, otherwise the address this
node's raylet registered with the cluster (the script joins the cluster to ask). A relative `--config` that is
not under the current folder is looked up in the distpatrol checkout (DISTPATROL_HOME, default
~/distpatrol, where the cluster YAMLs put it), since `ray submit` runs this script from the home
folder. RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER is set to 1 (unless it is set already) before Ray is
imported: distpatrol's default of 0 suits an embedded single-machine Ray only.

distpatrol must be installed on the node (the cluster YAMLs' setup_commands, or the image).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

#: Overrides that make `distpatrol train` join the cluster it runs in.
JOIN = ("backend=ray", "ray.address=auto")

#: `distpatrol train` options that take a value.
VALUED = ("--config", "-o", "--out", "--resume")

#: Port of the router `--router auto` opens (DISTPATROL_ROUTER_PORT changes it).
ROUTER_PORT = 7447


def split_router(args: list[str]) -> tuple[str, list[str]]:
    """(`--router` value, the other arguments); the value is "auto" when the option is absent."""
    router, rest, it = "auto", [], iter(args)
    for arg in it:
        if arg == "--router":
            router = next(it, "auto")
        elif arg.startswith("--router="):
            router = arg.split("=", 1)[1]
        else:
            rest.append(arg)
    return router, rest


def resolve_config(args: list[str], roots: list[Path]) -> list[str]:
    """`args` with a relative `--config` path that does not exist here replaced by its first match under `roots`."""
    out = list(args)
    for i, arg in enumerate(out):
        if arg == "--config" and i + 1 < len(out):
            index, value, prefix = i + 1, out[i + 1], ""
        elif arg.startswith("--config="):
            index, value, prefix = i, arg.split("=", 1)[1], "--config="
        else:
            continue
        path = Path(value).expanduser()
        if not path.is_absolute() and not path.exists():
            for root in roots:
                if (root / path).is_file():
                    out[index] = prefix + str(root / path)
                    break
        return out
    return out


def train_args(args: list[str], transport: list[str]) -> list[str]:
    """The `distpatrol train` command line: options, then the join and `transport` overrides, then the given overrides.

    Overrides come in one run after every option, as argparse wants them; later ones win.
    """
    options, overrides, it = [], [], iter(args)
    for arg in it:
        if arg in VALUED:
            options += [arg, next(it, "")]
        elif arg.startswith("-"):
            options.append(arg)
        else:
            overrides.append(arg)
    return ["train", *options, *JOIN, *transport, *overrides]


def transport_overrides(router: str, node_ip: str, router_port: int = ROUTER_PORT) -> tuple[list[str], str | None]:
    """(transport overrides, endpoint of a router this process must open, or None) for a `--router` value."""
    if router == "auto":
        endpoint = f"tcp/{node_ip}:{router_port}"
        return ["transport.mode=client", f"transport.router={endpoint}"], endpoint
    if router == "none":
        return ["transport.mode=peer", "transport.host=auto"], None
    if router.startswith(("tcp/", "tls/")):
        return ["transport.mode=client", f"transport.router={router}"], None
    raise SystemExit(f"entrypoint: --router {router!r}: expected auto, none, tcp/HOST:PORT or tls/HOST:PORT")


def node_ip() -> str:
    """This node's address as the other nodes see it: DISTPATROL_NODE_IP, else the one its raylet registered with the cluster.

    The second connects this process to the cluster (`ray.init(address="auto")`, which reads
    RAY_ADDRESS when set); distpatrol then finds Ray initialised and keeps that connection.
    """
    given = os.environ.get("DISTPATROL_NODE_IP")
    if given:
        return given
    import ray

    if not ray.is_initialized():
        ray.init(address="auto", log_to_driver=False)
    return ray.util.get_node_ip_address()


def _checkout_roots() -> list[Path]:
    """Where a relative `--config` may be found: DISTPATROL_HOME, and the checkout of an editable install."""
    roots = [Path(os.environ.get("DISTPATROL_HOME", "~/distpatrol")).expanduser()]
    try:
        import distpatrol

        roots.append(Path(distpatrol.__file__).resolve().parents[1])
    except ImportError:
        pass
    return roots


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "1")
    router, args = split_router(list(sys.argv[1:] if argv is None else argv))
    args = resolve_config(args, _checkout_roots())
    port = int(os.environ.get("DISTPATROL_ROUTER_PORT", ROUTER_PORT))
    transport, endpoint = transport_overrides(router, node_ip(), port)
    from distpatrol.cli import main as distpatrol_main

    if endpoint is None:
        return distpatrol_main(train_args(args, transport))
    from distpatrol.transport.zenoh import ZenohTransport

    with ZenohTransport(mode="router", listen=[endpoint]):
        print(f"[entrypoint] Zenoh router listening on {endpoint}", file=sys.stderr, flush=True)
        return distpatrol_main(train_args(args, transport))


if __name__ == "__main__":
    sys.exit(main())
