"""Interface adapters: each one a thin translation between one topic set and the simulator's
pure core (the World and the arm's own state machine and servo loops, `sim_bridge.arm`).

An adapter is a class built as `Adapter(sim)` (sim: the `sim_bridge.sim_node.Simulator`)
that creates its publishers, subscriptions and services on `sim.node` and offers
`publish_state(t_ns)`: publish one state sampled at simulated time t_ns (it takes `sim.lock`
to read the world). Commands go to the core under `sim.lock`; reports through `sim.warn` /
`sim.error`; recording through `sim.record`. Adding an interface touches no physics: register
its class in `ADAPTERS` and name it in the `interfaces` parameter.
"""

from __future__ import annotations

import importlib

# name -> "module:Class"
ADAPTERS = {"crtk": "sim_bridge.adapters.crtk:CrtkAdapter"}


def adapter_class(name: str):
    """The adapter class registered as `name`; ValueError listing the known ones."""
    if name not in ADAPTERS:
        raise ValueError(
            f"parameter interfaces: unknown interface '{name}' (known: {list(ADAPTERS)})"
        )
    module, _, cls = ADAPTERS[name].partition(":")
    return getattr(importlib.import_module(module), cls)
