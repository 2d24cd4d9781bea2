"""Model shapes and symmetries: the scorer is permutation-equivariant, its critic invariant."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from pipeline.config import ModelConfig
from pipeline.errors import ConfigError
from pipeline.rl.models import Permuted, make_actor, make_networks, slot_features

OBS = torch.tensor([[1.0, 0.62, -1.0, -1.0, -1.0], [0.3, -1.0, 1.0, 0.9, -1.0]])
PERM = torch.tensor([[4, 2, 0, 1, 3], [1, 0, 3, 4, 2]])


def test_paper_mlp_shapes() -> None:
    actor, critic = make_networks(ModelConfig(kind="paper_mlp", hidden=15), 5)
    assert actor(OBS).shape == (2, 5) and critic(OBS).shape == (2, 1)
    assert sum(p.numel() for p in actor.parameters()) == 5 * 15 + 15 + 15 * 5 + 5


def test_candidate_scorer_is_equivariant_and_its_critic_invariant() -> None:
    actor, critic = make_networks(ModelConfig(kind="candidate_scorer", hidden=8), 5)
    shuffled = OBS.gather(1, PERM)
    torch.testing.assert_close(actor(shuffled), actor(OBS).gather(1, PERM))
    torch.testing.assert_close(critic(shuffled), critic(OBS))
    assert actor(torch.cat([OBS, -torch.ones(2, 3)], 1)).shape == (2, 8)   # any n_max


def test_slot_features() -> None:
    feats = slot_features(OBS[:1])
    assert feats[0, 1].tolist() == pytest.approx([0.62, 1.0, -0.38])
    assert feats[0, 2].tolist() == [-1.0, 0.0, -2.0]


def test_permuted_maps_scores_back_to_slot_order() -> None:
    torch.testing.assert_close(Permuted(nn.Identity())(OBS, PERM), OBS)


def test_masked_actor_never_picks_an_invalid_slot() -> None:
    actor = make_actor(make_networks(ModelConfig(kind="paper_mlp"), 5)[0], masked=True)
    obs = OBS.repeat(200, 1)
    td = actor(TensorDict({"observation": obs, "action_mask": obs > 0}, batch_size=[400]))
    assert (obs.gather(1, td["action"][:, None]) > 0).all()


def test_unknown_kind_is_a_config_error() -> None:
    cfg = ModelConfig.model_construct(kind="transformer", hidden=4)
    with pytest.raises(ConfigError, match="paper_mlp, candidate_scorer"):
        make_networks(cfg, 5)


def test_curriculum_schedules_and_performance_rule() -> None:
    from pipeline.config import CurriculumConfig
    from pipeline.rl.curriculum import Curriculum

    exp = Curriculum(CurriculumConfig(kind="exponential", decay_frames=100))
    assert exp.update(50, []) == pytest.approx(10 ** 0.5)
    perf = Curriculum(CurriculumConfig(kind="performance", window=4, threshold=0.75,
                                       factor=0.5))
    assert perf.update(10, [True, False, True]) == 10.0       # window not full yet
    assert perf.update(20, [True]) == 5.0                     # 3/4 successes: lowered
    assert perf.update(30, [False] * 4) == 5.0
    assert perf.update(40, [True] * 4) == 2.5
    for _ in range(3):
        perf.update(50, [True] * 4)
    assert perf.alpha == 1.0                                  # never below alpha_end
    state = perf.state_dict()
    again = Curriculum(perf.cfg)
    again.load_state_dict(state)
    assert again.alpha == 1.0
