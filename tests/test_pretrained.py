"""Every shipped model (``training/pretrained/<name>``) loads by name after its files pass the
sha256 manifest, deploys what it was trained with (its shield, its observation length), and
flies a short episode of its own env config with commands inside the action box."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training import policy as P  # noqa: E402
from uav_pursuit_env import UAVPursuitConfig  # noqa: E402
from uav_pursuit_env.evaluation.rollout import rollout  # noqa: E402
from uav_pursuit_env.sim.core import obs_dim  # noqa: E402

SHIPPED = P.pretrained_names()


def test_every_mixed_evader_model_is_shipped():
    assert {"ppo_2uav_mixed", "ppo_5uav_mixed", "ppo_10uav_mixed"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_model_loads_verified_and_flies_a_short_episode(name):
    P.verify_pretrained(P.PRETRAINED / name)
    pol = P.LearnedPolicy(name)
    cfg = pol.env_config
    assert cfg is not None and pol.obs_dim == obs_dim(cfg)
    safety = pol.run_config.get("safety") or {}
    assert (pol.shield is not None) == bool(safety.get("shield"))
    short = UAVPursuitConfig.from_dict({**cfg.to_dict(), "max_cycles": 3})
    seen = []

    def act(obs):
        a = np.asarray(pol(obs))
        seen.append(a)
        return a

    res = rollout(short, act, [7])
    assert len(seen) == 3 and all(a.shape == (1, cfg.n_uavs, 2) for a in seen)
    assert all(np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0 + 1e-9) for a in seen)
    assert np.isfinite(res.tracking_cost).all() and res.tracking_cost[0] > 0
