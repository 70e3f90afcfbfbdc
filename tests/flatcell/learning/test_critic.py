"""The critic Q(S, a) and one round of joint RL on small, synthetic data."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flatcell.learning.critic import (
    Critic,
    CriticConfig,
    CriticEnsemble,
    action_blobs,
    load_critic,
)
from flatcell.learning.networks import ActionNet, ProposalNet
from flatcell.learning.rl import (
    RLConfig,
    actor_loss,
    actor_parameters,
    anchor_discs,
    fill_grasp,
    run_round,
    spacing_unit,
    spearman,
    within_state,
)
from flatcell.learning.rl_data import Tuples, split_by_trial

SIZE = 16
SMALL = CriticConfig(image_size=SIZE, widths=(8, 16), fusion="gating", members=2)
UNIT = spacing_unit(12, 160)  # a 12 px grid in a 160 px crop, as the shipped policies saw


def states(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    mask = (torch.rand(n, 1, SIZE, SIZE, generator=g) > 0.3).float()
    return {"seg": torch.rand(n, 1, SIZE, SIZE, generator=g) * mask,
            "grasp": torch.rand(n, 1, SIZE, SIZE, generator=g), "mask": mask}


def test_shapes() -> None:
    s = states(5)
    c = Critic(SIZE, (8, 16), "gating")
    assert c(s["seg"], s["grasp"], s["mask"], torch.rand(5, 4)).shape == (5,)
    ens = CriticEnsemble(SMALL)
    assert ens(s["seg"], s["grasp"], s["mask"], torch.rand(5, 4)).shape == (2, 5)
    assert ens.pessimistic(s["seg"], s["grasp"], s["mask"], torch.rand(5, 4)).shape == (5,)
    one = {k: v[:1] for k, v in s.items()}
    q = ens.rank_actions(one["seg"], one["grasp"], one["mask"], torch.rand(7, 4))
    assert q.shape == (7,)
    # rank_actions is the ensemble's minimum, the trunk computed once for all actions.
    acts = torch.rand(3, 4)
    full = ens.pessimistic(one["seg"].expand(3, -1, -1, -1), one["grasp"].expand(3, -1, -1, -1),
                           one["mask"].expand(3, -1, -1, -1), acts)
    ens.eval()
    torch.testing.assert_close(ens.rank_actions(one["seg"], one["grasp"], one["mask"], acts),
                               ens.eval().pessimistic(one["seg"].expand(3, -1, -1, -1),
                                                      one["grasp"].expand(3, -1, -1, -1),
                                                      one["mask"].expand(3, -1, -1, -1), acts))
    assert full.shape == (3,)


def test_a_critic_that_sees_the_action_drawn_into_the_image() -> None:
    s = states(4)
    ens = CriticEnsemble(CriticConfig(image_size=SIZE, widths=(8, 16), members=2,
                                      action_maps=True)).eval()
    blobs = action_blobs(torch.tensor([[0.25, 0.5, 0.75, 0.5]]), SIZE)
    assert blobs.shape == (1, 2, SIZE, SIZE)
    # Each bump peaks at its point's network pixel (0.25 · 16 − 0.5 = 3.5 → between 3 and 4).
    assert blobs[0, 0, 7:9, 3:5].min() == blobs[0, 0].max()
    one = {k: v[:1] for k, v in s.items()}
    acts = torch.rand(5, 4, requires_grad=True)
    q = ens.rank_actions(one["seg"], one["grasp"], one["mask"], acts.detach())
    torch.testing.assert_close(q, ens.pessimistic(*(one[k].expand(5, -1, -1, -1) for k in
                                                    ("seg", "grasp", "mask")), acts.detach()))
    # The actor's gradient reaches the action through the drawn discs too.
    ens.pessimistic(s["seg"][:1].expand(5, -1, -1, -1), s["grasp"][:1].expand(5, -1, -1, -1),
                    s["mask"][:1].expand(5, -1, -1, -1), acts).sum().backward()
    assert acts.grad is not None and bool((acts.grad != 0).all())
    assert load_critic({"critic": ens.state_dict(), "critic_config": ens.cfg.as_dict()}) \
        .cfg.action_maps


def test_q_learns_a_reward_of_the_action() -> None:
    """R = −‖a − a*‖: the critic must read the action, not only the state."""
    torch.manual_seed(0)
    target = torch.tensor([0.3, 0.4, 0.7, 0.5])
    s = states(256, seed=1)
    a = torch.rand(256, 4)
    r = -(a - target).norm(dim=1)
    c = Critic(SIZE, (8, 16), "gating")
    opt = torch.optim.Adam(c.parameters(), lr=3e-3)
    for _ in range(200):
        idx = torch.randint(0, 256, (32,))
        loss = torch.nn.functional.mse_loss(c(s["seg"][idx], s["grasp"][idx], s["mask"][idx],
                                              a[idx]), r[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    c.eval()
    test = states(64, seed=2)
    a_test = torch.rand(64, 4)
    with torch.no_grad():
        q = c(test["seg"], test["grasp"], test["mask"], a_test)
    r_test = -(a_test - target).norm(dim=1)
    assert float(torch.nn.functional.mse_loss(q, r_test)) < 0.005  # R's variance is ~0.03
    assert spearman(q.numpy(), r_test.numpy()) > 0.95


def test_spearman() -> None:
    x = np.array([1.0, 2.0, 3.0, 4.0])
    assert spearman(x, x ** 3) == pytest.approx(1.0)
    assert spearman(x, -x) == pytest.approx(-1.0)
    assert spearman(np.array([1.0, 1.0, 2.0]), np.array([0.0, 0.0, 1.0])) == pytest.approx(1.0)
    assert np.isnan(spearman(x[:2], x[:2]))


def tuples(n: int, seed: int = 0) -> Tuples:
    rng = np.random.default_rng(seed)
    mask = (rng.random((n, 1, SIZE, SIZE)) > 0.3).astype(np.float32)
    action = rng.random((n, 4)).astype(np.float32)
    explored = np.arange(n) % 2 == 0
    return Tuples(seg=(rng.random((n, 1, SIZE, SIZE)) * mask).astype(np.float32),
                  candidates=(rng.random((n, 1, SIZE, SIZE)) > 0.9).astype(np.float32),
                  mask=mask, action=action, policy_action=action.copy(),
                  reward=(-np.abs(action - 0.5).sum(1)).astype(np.float32), explored=explored,
                  trial_ids=np.arange(n) // 2, state_ids=np.arange(n),
                  coverage_after=np.full(n, 0.9, np.float32))


def nets() -> tuple[ProposalNet, ActionNet]:
    torch.manual_seed(0)
    return (ProposalNet(width=4).eval(),
            ActionNet(widths=(8, 16), image_size=SIZE, fusion="gating").eval())


def test_one_joint_step_raises_the_critics_value_of_the_actors_action() -> None:
    pn, an = nets()
    data = fill_grasp(pn, tuples(32))
    critic = CriticEnsemble(SMALL)
    b = {k: v for k, v in data.tensors().items()}
    cfg = RLConfig(critic=SMALL, alpha=1.0, actor_lr=1e-3, pn_lr=1e-4, spacing_unit=10.0)

    def q_of_actor() -> float:
        with torch.no_grad():
            a = an(b["seg"], pn(b["seg"], b["candidates"]), b["mask"])
            return float(critic.pessimistic(b["seg"], b["grasp"], b["mask"], a).mean())

    critic.eval()
    before = q_of_actor()
    opt = torch.optim.Adam(actor_parameters(pn, an, cfg))
    for p in pn.parameters():
        p.requires_grad_(False)
    for p in pn.decoder_parameters():
        p.requires_grad_(True)
    loss, metrics = actor_loss(pn, an, critic, b, cfg)
    opt.zero_grad()
    loss.backward()
    assert all(p.grad is None for p in pn.enc.parameters())  # the encoder stays frozen
    assert any(p.grad is not None for p in pn.decoder_parameters())
    opt.step()
    assert q_of_actor() > before
    assert set(metrics) == {"actor_loss", "imitation", "q_actor", "pn_anchor", "pn_imitation"}


def test_the_pn_decoder_learns_the_anchors_discs() -> None:
    pn, an = nets()
    data = fill_grasp(pn, tuples(16))
    data.anchor = np.tile(np.array([0.25, 0.5, 0.75, 0.5], np.float32), (16, 1))
    b = data.tensors()
    discs = anchor_discs(b["anchor"], SIZE, radius=2)
    assert discs.shape == (16, 1, SIZE, SIZE)
    # Two discs of radius 2 (13 px each) centred on the points' network pixels.
    assert float(discs[0].sum()) == 26 and float(discs[0, 0, 7, 3]) == 1.0
    cfg = RLConfig(critic=SMALL, pn_lr=1e-2, pn_imitation=1.0, pn_anchor=0.0, actor_lr=0.0,
                   spacing_unit=UNIT)
    critic = CriticEnsemble(SMALL).eval()
    for p in pn.parameters():
        p.requires_grad_(False)
    for p in pn.decoder_parameters():
        p.requires_grad_(True)
    opt = torch.optim.Adam(actor_parameters(pn, an, cfg))
    losses = []
    for _ in range(5):
        loss, metrics = actor_loss(pn, an, critic, b, cfg)
        losses.append(metrics["pn_imitation"])
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert losses[-1] < losses[0]


def test_within_state_ranking_and_regret() -> None:
    r = np.array([0.1, 0.5, 0.9, 0.2, 0.4, 0.0])
    states = np.array([1, 1, 1, 2, 2, 3])  # state 3 was tried once: it does not count
    good = within_state(r.copy(), r, states)
    assert good == {"val_within_spearman": 1.0, "val_regret": 0.0}
    bad = within_state(-r, r, states)
    assert bad["val_within_spearman"] == -1.0
    assert bad["val_regret"] == pytest.approx(((0.9 - 0.1) + (0.4 - 0.2)) / 2)


def test_a_round_logs_its_curves_and_leaves_its_inputs_alone() -> None:
    pn, an = nets()
    data = fill_grasp(pn, tuples(48))
    train, val = split_by_trial(data, 0.25, seed=0)
    assert not set(train.trial_ids) & set(val.trial_ids)
    before = {k: v.clone() for k, v in an.state_dict().items()}
    cfg = RLConfig(critic=SMALL, pretrain_epochs=2, joint_epochs=2, batch=8, threads=1,
                   spacing_unit=UNIT)
    seen = []
    res = run_round(pn, an, None, train, val, cfg, lambda *a: seen.append(a[:3]))
    assert [s[:2] for s in seen] == [("critic", 1), ("critic", 2), ("joint", 3), ("joint", 4)]
    iterations = len(res.curves["critic"]["critic_loss"])
    joint = len(res.curves["actor"]["actor_loss"])
    assert joint == 2 * int(np.ceil((~train.explored).sum() / 8))
    assert iterations == joint + 2 * int(np.ceil(train.explored.sum() / 8))
    assert set(res.curves["critic"]) == {"critic_loss", "mean_q", "batch_reward"}
    assert len(res.curves["critic_val"]["val_spearman"]) == 4
    assert all(torch.equal(v, an.state_dict()[k]) for k, v in before.items())
    assert res.figures["joint_iterations"] == joint
    # Round 2 starts from round 1's critic and skips pre-training.
    res2 = run_round(res.pn, res.an, res.critic, train, val,
                     RLConfig(critic=SMALL, pretrain_epochs=0, joint_epochs=1, batch=8,
                              threads=1, spacing_unit=UNIT))
    assert res2.figures["pretrain_iterations"] == 0


def test_joint_training_needs_the_policys_own_actions() -> None:
    pn, an = nets()
    data = fill_grasp(pn, tuples(8))
    data.explored[:] = True
    with pytest.raises(ValueError, match="no exploitation tuples"):
        run_round(pn, an, None, data, data.subset(np.arange(0)),
                  RLConfig(critic=SMALL, spacing_unit=UNIT))


def test_the_imitation_unit_is_one_spacing_of_the_crop_and_always_given() -> None:
    assert UNIT == 0.075  # the shipped rounds' value (models/rl-*.pt), now derived
    assert spacing_unit(12, 256) == 12 / 256  # a parent that saw the whole image
    with pytest.raises(ValueError, match="12 px candidate spacing in a 8 px crop"):
        spacing_unit(12, 8)
    with pytest.raises(TypeError, match="spacing_unit"):
        RLConfig(critic=SMALL)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="positive"):
        RLConfig(critic=SMALL, spacing_unit=0.0)
