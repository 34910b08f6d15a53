"""Turn a config and its torch checkpoints into the runtime's NumPy spec and weights."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from comanip.config import component


def _linear_layers(module: torch.nn.Module, prefix: str) -> tuple[dict, int]:
    layers = [m for m in module.modules() if isinstance(m, torch.nn.Linear)]
    arrays = {}
    for k, m in enumerate(layers):
        arrays[f"{prefix}/W{k}"] = m.weight.detach().double().numpy()
        arrays[f"{prefix}/b{k}"] = m.bias.detach().double().numpy()
    return arrays, len(layers)


def build_spec(cfg: DictConfig, intent: str | Path | None = None,
               agent: str | Path | None = None) -> tuple[dict, dict[str, np.ndarray]]:  # fmt: skip
    from comanip.stages.resolve import prepare

    cfg = prepare(cfg, skip=tuple(k for k, given in (("intent", intent), ("agent", agent))
                                  if given is not None))  # fmt: skip
    from comanip.sim.plant import make_plant
    from comanip.sim.safety import make_shield
    from comanip.sim.schedule import make_schedule

    sched, plant, shield = make_schedule(cfg), make_plant(cfg), make_shield(cfg)
    G_fixed = component(cfg, "agent").pinned_gain(cfg)
    spec = {
        "dt": float(cfg.plant.dt), "decision_ticks": int(cfg.env.decision_ticks),
        "obs_ticks": int(cfg.env.obs_ticks), "multipliers": [float(m) for m in cfg.env.multipliers],
        "agent": str(cfg.agent.kind), "G_fixed": G_fixed,
        "G_min": sched.G_min, "G_nom": sched.G_nom, "G_max": sched.G_max, "c": sched.c,
        "alpha": sched.alpha, "I_lim": sched.I_lim, "beta": sched.beta,
        "admittance": list(plant._adm), "shield": asdict(shield.limits),
        "intent": cfg.intent.kind == "ann", "intent_window": int(cfg.intent.window),
        "leaky_slope": float(cfg.intent.leaky_slope),
    }  # fmt: skip
    arrays: dict[str, np.ndarray] = {}
    if spec["intent"]:
        from comanip.intent.estimator import load_intent_net

        path = intent or cfg.intent.checkpoint
        net, _ = load_intent_net(path, cfg)
        layers, spec["intent_layers"] = _linear_layers(net.mlp, "intent")
        arrays.update(layers)
        arrays["intent/mean"] = net.mean.double().numpy()
        arrays["intent/std"] = net.std.double().numpy()
    if spec["agent"] == "ddqn":
        from comanip.agents.policies import load_ddqn_policy

        path = agent or cfg.agent.checkpoint
        policy = load_ddqn_policy(path, cfg)
        layers, spec["q_layers"] = _linear_layers(policy[1], "q")
        arrays.update(layers)
        arrays["q/loc"] = policy[0].loc.double().numpy()
        arrays["q/scale"] = policy[0].scale.double().numpy()
    return spec, arrays


def reference_spec(cfg: DictConfig) -> dict:
    """The plant and shield numbers of a config, to check an export against
    (:meth:`comanip.robot.runtime.Controller.from_export`)."""
    from comanip.sim.plant import make_plant
    from comanip.sim.safety import make_shield

    p = cfg.plant
    return {
        "dt": float(p.dt), "G_min": float(p.G_min), "G_nom": float(p.G_nom),
        "G_max": float(p.G_max), "admittance": list(make_plant(cfg)._adm),
        "shield": asdict(make_shield(cfg).limits),
    }  # fmt: skip
