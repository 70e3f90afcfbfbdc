"""Job kinds and their parameters. Each kind validates its own params; errors say what is wrong."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal, TypedDict, cast

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from flatcell.errors import InvalidInput
from flatcell.fields import INT32_MAX, Text
from flatcell.policies import BUILTIN
from flatcell.seedlists import SEED_LIMIT

FabricCode = Literal["I", "II", "III", "IV"]
Tier = Literal["buckles", "corner"]
Source = Literal["human", "oracle"]


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid")
    # True: queued by the system itself, not offered in the dashboard's "New job" form
    # (GET /api/job-kinds still lists it, marked internal).
    internal: ClassVar[bool] = False


# Trials keep their seed in a 32-bit column (flatcell.seedlists.SEED_LIMIT): a job's seeds,
# seed_start to seed_start + count - 1, must all fit.
SeedStart = Annotated[int, Field(ge=0, le=SEED_LIMIT - 1, description=(
    f"the first seed; the job's seeds are seed_start, seed_start + 1, …, all below {SEED_LIMIT}"))]
# A policy name: a built-in, or learned/NAME@VERSION with options.
# "format": "policy" tells forms (the dashboard's) to offer GET /api/policies.
PolicyName = Annotated[Text, Field(min_length=1, max_length=200,
                                   json_schema_extra={"format": "policy"})]


def _seeds_fit(seed_start: int, n: int, what: str) -> None:
    if seed_start + n > SEED_LIMIT:
        raise ValueError(f"seed_start {seed_start} + {what} {n} runs past the largest seed "
                         f"{SEED_LIMIT - 1}")


LEARNED_PREFIX = "learned/"
# Decision options a learned policy takes after its name:
# learned/il@1?decision=an&avoid_repeats=false
LEARNED_OPTIONS: dict[str, tuple[str, ...]] = {"decision": ("an", "pn", "critic"),
                                               "snap": ("true", "false"),
                                               "avoid_repeats": ("true", "false"),
                                               "tta": ("true", "false"),
                                               "top_k": tuple(str(k) for k in range(1, 65))}


class LearnedOptions(TypedDict, total=False):
    """The decision options a learned policy's name may set (LearnedPolicy's keywords)."""

    decision: Literal["an", "pn", "critic"]
    snap: bool
    avoid_repeats: bool
    tta: bool
    top_k: int


def parse_learned(name: str) -> tuple[str, LearnedOptions]:
    """learned/NAME@V[?key=value&...] → (learned/NAME@V, options); ValueError naming the fault."""
    base, _, query = name.partition("?")
    options: dict[str, str | bool | int] = {}
    for item in filter(None, query.split("&")):
        key, _, value = item.partition("=")
        if key not in LEARNED_OPTIONS:
            raise ValueError(
                f"unknown option {key!r} of {base}; choose from {sorted(LEARNED_OPTIONS)}")
        if value not in LEARNED_OPTIONS[key]:
            allowed = "1 to 64" if key == "top_k" else list(LEARNED_OPTIONS[key])
            raise ValueError(f"{key}={value!r} in {name!r}: choose from {allowed}")
        options[key] = value if key == "decision" else int(value) if key == "top_k" \
            else value == "true"
    return base, cast(LearnedOptions, options)  # keys and values checked above


def _known_policy(name: str) -> str:
    """Built-ins by name; learned checkpoints as learned/NAME@VERSION, with options (checked
    against the database when the job is created)."""
    if name in BUILTIN:
        return name
    if name.startswith(LEARNED_PREFIX) and "@" in name:
        parse_learned(name)
        return name
    raise ValueError(f"unknown policy {name!r}; choose from {sorted(BUILTIN)} "
                     f"or a trained learned/NAME@VERSION")


class Fault(_Params):
    """A fault drill before this operation (tests, rehearsals): ``nan`` corrupts the simulation
    (the step is unstable, the trial fails), ``unreachable`` makes the arms refuse the move (the
    policy tries again). Cells without fault drills refuse the job."""

    trial: int = Field(ge=0, le=INT32_MAX)
    step: int = Field(ge=0, le=INT32_MAX)
    kind: Literal["nan", "unreachable"] = "nan"


class GenerateParams(_Params):
    """Render `count` seeded deformed fabrics into the labelling queue."""

    count: int = Field(ge=1, le=100_000)
    fabric: FabricCode = "I"
    tier: Tier = "buckles"
    seed_start: SeedStart = 0

    @model_validator(mode="after")
    def _seeds(self) -> GenerateParams:
        _seeds_fit(self.seed_start, self.count, "count")
        return self


class LabelOracleParams(GenerateParams):
    """Like generate, and the simulation oracle labels each image (source: oracle)."""


class EpisodeParams(_Params):
    policy: PolicyName
    trials: int = Field(ge=1, le=10_000)
    fabric: FabricCode = "I"
    tier: Tier = "buckles"
    max_ops: int = Field(10, ge=1, le=100)
    seed_start: SeedStart = 0
    fault: Fault | None = None

    @model_validator(mode="after")
    def _seeds(self) -> EpisodeParams:
        _seeds_fit(self.seed_start, self.trials, "trials")
        return self

    @field_validator("policy")
    @classmethod
    def _policy(cls, v: str) -> str:
        return _known_policy(v)


class FlattenParams(EpisodeParams):
    """Run a policy on `trials` seeded starts, each to 95% coverage or `max_ops` operations."""


class CollectParams(EpisodeParams):
    """RL data: the policy's actions (exploitation) or with Gaussian noise (exploration)."""

    sigma_px: float = Field(6.0, ge=0.0, le=64.0)
    explore_fraction: float = Field(0.5, ge=0.0, le=1.0)
    branches: int = Field(0, ge=0, le=8, description=(
        "simulated cells only: at every step, also try this many other pairs (the step's "
        "pair plus N(0, branch_sigma_px²) px) from the step's state, each undone, and store "
        "them as exploration tuples of that state"))
    branch_sigma_px: float = Field(12.0, gt=0.0, le=64.0)
    branch_top: int = Field(0, ge=0, le=8, description=(
        "learned policies: how many of the branches are the policy's next candidate pairs "
        "(its AN's, its PN map's and the map's best: what its critic decision chooses among) "
        "rather than noisy variants of its pair"))

    @model_validator(mode="after")
    def _branch_top(self) -> CollectParams:
        if self.branch_top > self.branches:
            raise ValueError(f"branch_top ({self.branch_top}) is more than branches "
                             f"({self.branches})")
        return self


class EvaluateParams(_Params):
    """The paper's protocol: every policy on the same stored seeds, per fabric type."""

    policies: list[PolicyName] = Field(min_length=1, max_length=16)
    fabrics: list[FabricCode] = Field(default_factory=lambda: list[FabricCode](["I"]),
                                      min_length=1)
    tier: Tier = "buckles"
    seed_list: Annotated[Text, Field(min_length=1, max_length=64)] = "table2"
    seeds: int | None = Field(None, ge=1, le=10_000, description="use only the first N seeds")
    max_ops: int = Field(10, ge=1, le=100)

    @field_validator("policies")
    @classmethod
    def _policies(cls, v: list[str]) -> list[str]:
        for name in v:
            _known_policy(name)
        if len(set(v)) != len(v):
            raise ValueError("a policy is listed twice")
        return v

    @field_validator("fabrics")
    @classmethod
    def _fabrics(cls, v: list[str]) -> list[str]:
        # Each (policy, fabric) is one Table 2 row: a fabric listed twice would run its trials
        # twice and count every seed twice in that row.
        if len(set(v)) != len(v):
            raise ValueError("a fabric is listed twice")
        return v


class TrainParams(_Params):
    """Imitation learning of PN then AN from labelled images; registers a policy version."""

    name: str = Field("pa", min_length=1, max_length=48, pattern=r"^[A-Za-z0-9_-]+$")
    sources: list[Source] = Field(default_factory=lambda: list[Source](["human", "oracle"]),
                                  min_length=1)
    image_size: int = Field(64, ge=32, le=512)
    crop_side: int | None = Field(160, ge=32, le=2048,
                                  description="the networks see a crop of at least this many "
                                  "source pixels around the fabric; null: the whole image")
    min_grasp_radius: int = Field(2, ge=1, le=16, description="the PN's target discs are at "
                                  "least this many network pixels in radius")
    pn_width: int = Field(16, ge=2, le=128)
    pn_epochs: int = Field(40, ge=1, le=1000)
    an_epochs: int = Field(40, ge=1, le=1000)
    proj_from_epoch: int = Field(31, ge=1, le=INT32_MAX)
    use_projection: bool = True
    fusion: Literal["attention", "gating"] = "attention"
    pn_batch: int = Field(32, ge=1, le=1024)
    an_batch: int = Field(32, ge=1, le=1024)
    pn_lr: float = Field(1e-3, gt=0, le=1, description="paper: 5e-4")
    an_lr: float = Field(3e-4, gt=0, le=1, description="paper: 1e-4")
    max_samples: int | None = Field(None, ge=2, le=INT32_MAX)
    min_human_reward: float | None = Field(
        None, ge=-100, le=100, description="leave out human labels whose execution on the "
        "simulated cell measured a lower reward (labels never executed stay)")
    pn_from: PolicyName | None = Field(None, description="reuse the PN of learned/NAME@VERSION "
                                       "(same data and seed: an AN-only ablation)")
    seed: int = Field(0, ge=0, le=INT32_MAX)
    device: Literal["cpu", "cuda"] = "cpu"

    @model_validator(mode="after")
    def _projection_reached(self) -> TrainParams:
        # Epochs count from 1: from proj_from_epoch on, the AN's loss adds L_proj.
        if self.use_projection and self.proj_from_epoch > self.an_epochs:
            raise ValueError(
                f"proj_from_epoch {self.proj_from_epoch} is past an_epochs {self.an_epochs}: "
                "the projection loss would never be used; set proj_from_epoch to at most "
                "an_epochs, or use_projection to false")
        return self

    @field_validator("image_size")
    @classmethod
    def _pow2(cls, v: int) -> int:
        if v % 16:
            raise ValueError("image_size must be a multiple of 16 (four 2× poolings)")
        return v


class ExecuteLabelParams(_Params):
    """Internal (queued by the annotation service, never by clients): carry out a submitted
    label on the simulated cell from its image's start, one operation."""

    internal: ClassVar[bool] = True
    annotation_id: int = Field(ge=1, le=2**63 - 1)


class RLParams(_Params):
    """One round of joint RL (paper §3.3) from a learned policy and the tuples of collect jobs;
    registers learned/NAME@VERSION whose parent is ``parent``."""

    parent: PolicyName = Field(description="the learned/NAME@VERSION the round starts from")
    collect_jobs: list[Annotated[int, Field(ge=1, le=INT32_MAX)]] = Field(
        min_length=1, max_length=64, description="the collect jobs whose steps are the data")
    name: str = Field("rl", min_length=1, max_length=48, pattern=r"^[A-Za-z0-9_-]+$")
    pretrain_epochs: int | None = Field(
        None, ge=0, le=1000, description="critic pre-training on the exploration tuples; "
        "null: 30 for a parent without a critic (round 1), 0 when the round starts from the "
        "parent's critic (round 2)")
    joint_epochs: int = Field(3, ge=1, le=1000, description="passes over the exploitation "
                              "tuples of joint actor-critic training")
    alpha: float = Field(1.0, ge=0, le=100, description="TD3+BC's α: the normalised Q's "
                         "weight against the imitation term")
    critic_lr: float = Field(1e-3, gt=0, le=1)
    joint_critic_lr: float = Field(3e-4, gt=0, le=1)
    actor_lr: float = Field(1e-4, ge=0, le=1)
    pn_lr: float = Field(1e-5, ge=0, le=1, description="the PN decoder's rate; 0 freezes it")
    batch: int = Field(32, ge=2, le=1024)
    critics: int = Field(2, ge=1, le=8, description="critic ensemble members (minimum taken)")
    critic_action_maps: bool = Field(False, description="beyond the paper: the critic also "
                                     "sees the action drawn into the image; a parent critic "
                                     "of the other kind is not continued")
    anchor: Literal["best", "parent"] = Field(
        "best", description="the actor's imitation target: the best pair tried from the state "
        "(collect branches) where it beat the parent's by anchor_margin, else the parent's")
    anchor_margin: float = Field(0.05, ge=0, le=2)
    pn_imitation: float = Field(0.0, ge=0, le=100, description="weight of the PN decoder's "
                                "imitation of the anchor (Dice + BCE); 0: off")
    pn_anchor: float = Field(1.0, ge=0, le=100, description="weight of the MSE holding the "
                             "PN's map near the parent's")
    decision: Literal["an", "pn", "critic"] = Field(
        "an", description="the new policy's default decision (an: the paper's actor)")
    seed: int = Field(0, ge=0, le=INT32_MAX)
    device: Literal["cpu", "cuda"] = "cpu"

    @field_validator("parent")
    @classmethod
    def _learned(cls, v: str) -> str:
        if not v.startswith(LEARNED_PREFIX):
            raise ValueError(f"the parent must be a learned policy (learned/NAME@VERSION), "
                             f"not {v!r}")
        return _known_policy(v)

    @field_validator("collect_jobs")
    @classmethod
    def _unique(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v):
            raise ValueError("a collect job is listed twice")
        return v


# Kinds only the core queues (POST /api/jobs refuses them); workers run them first.
INTERNAL_KINDS: dict[str, type[_Params]] = {"execute-label": ExecuteLabelParams}


KINDS: dict[str, type[_Params]] = {
    "train": TrainParams,
    "generate": GenerateParams,
    "flatten": FlattenParams,
    "collect": CollectParams,
    "evaluate": EvaluateParams,
    "label-oracle": LabelOracleParams,
    "rl": RLParams,
}


def validate_params(kind: str, params: dict) -> dict:
    """The params as stored (defaults filled in), or InvalidInput naming every problem."""
    model = KINDS.get(kind)
    if model is None:
        raise InvalidInput(f"unknown job kind {kind!r}; choose from {sorted(KINDS)}")
    try:
        return model.model_validate(params).model_dump(mode="json")
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'params'}: "
            f"{e['msg'].removeprefix('Value error, ')}"
            for e in exc.errors()
        )
        raise InvalidInput(f"invalid {kind} params: {problems}") from None
