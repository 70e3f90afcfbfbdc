"""An rl job's round settings come from its params, the parent's training and the deployment's
grid: none of RLConfig's own defaults stand in for the job's."""

from __future__ import annotations

import typing

from flatcell.jobs.params import INTERNAL_KINDS, KINDS, RLParams
from flatcell.learning.train import TrainConfig
from worker.kinds import RUNNERS
from worker.rl import rl_config


def test_a_rounds_settings_are_its_params_and_its_parents_crop() -> None:
    p = RLParams(parent="learned/il@1", collect_jobs=[1], critics=3, critic_action_maps=True)
    cfg = rl_config(p, pretrain_epochs=7, train_cfg=TrainConfig(image_size=64, crop_side=160),
                    spacing_px=12, image_side=256)
    assert (cfg.joint_epochs, cfg.anchor, cfg.pretrain_epochs) == (3, "best", 7)  # RLConfig: 10
    assert (cfg.critic.image_size, cfg.critic.members, cfg.critic.action_maps) == (64, 3, True)
    assert cfg.spacing_unit == 0.075  # 12 px in a 160 px crop, as the shipped rounds had it
    whole = rl_config(p, pretrain_epochs=0, train_cfg=TrainConfig(image_size=64, crop_side=None),
                      spacing_px=12, image_side=256)
    assert whole.spacing_unit == 12 / 256  # a parent that saw the whole image
    assert rl_config(p, pretrain_epochs=0, train_cfg=TrainConfig(crop_side=160), spacing_px=16,
                     image_side=256).spacing_unit == 0.1  # a coarser grid


def test_every_kind_runs_on_its_own_params_model() -> None:
    models = {**KINDS, **INTERNAL_KINDS}
    assert set(RUNNERS) == set(models)
    for kind, runner in RUNNERS.items():
        assert typing.get_type_hints(runner)["p"] is models[kind], kind
