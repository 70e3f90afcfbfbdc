"""Job kinds and their parameters: the one owner of every parameter and its default.

Each kind's params model validates its own params (errors say what is wrong) and says what the
queue needs of it: its size (`units`), whether it shards, which quota it counts against and the
learned policies it names. The service validates a job's params once, when the job is created,
and stores them with every default filled in; the worker parses the stored params into the
same model once, when it starts the job (`parse_stored`), and runs it on the typed model: no
code past this module restates a default."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal, TypedDict, cast

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from flatcell.appearances import AppearanceSet, check_trainable
from flatcell.errors import InvalidInput
from flatcell.fields import INT32_MAX, Text
from flatcell.seedlists import SEED_LIMIT

FabricCode = Literal["I", "II", "III", "IV"]
# The simulator's starts (sim/states.py TIERS) and cut pieces (sim/shapes.py SHAPES); the core
# cannot import the simulator, tests/flatcell/jobs/test_params.py holds the two lists equal.
Tier = Literal["buckles", "corner", "crumpled"]
Shape = Literal["square", "rectangle", "circle", "shirt-front"]
DO_NO_HARM_HELP = ("stop a trial that keeps making the cloth worse: two operations in a row "
                   "each losing over 2 points of coverage, or 10 points under its start "
                   "(docs/starts.md)")
SHAPE_HELP = ("the cut piece: square (the paper's 350 mm), rectangle (2:1), circle or "
              "shirt-front (a shirt's left front panel); docs/starts.md")
Source = Literal["human", "oracle"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class JobParams(_Strict):
    """A job kind's params. What the queue asks of every kind; a kind overrides what differs."""

    # True: queued by the system itself, not offered in the dashboard's "New job" form
    # (GET /api/job-kinds still lists it, marked internal).
    internal: ClassVar[bool] = False
    # True: a job of more than FLATCELL_SHARD_TRIALS units is queued as shards of trials.
    shardable: ClassVar[bool] = False
    # The per-job limit the API holds its size to (FLATCELL_MAX_JOB_IMAGES / _TRIALS); None:
    # no limit. `quota_field`: the field its size grows with, which forms bound by the quota.
    quota: ClassVar[Literal["images", "trials"] | None] = None
    quota_field: ClassVar[str | None] = None

    def units(self) -> int:
        """The job's size, its progress denominator: images, trials or epochs."""
        return 1

    def learned_policies(self) -> list[str]:
        """The policies it names (learned ones are looked up when the job is created)."""
        return []

    def shared_with(self, config: Any) -> dict[str, Any]:
        """Its values of the fields the dataclass ``config`` has too, by name: what a job hands
        on to a library's config (TrainConfig, RLConfig), so the config's own defaults never
        stand in for the job's."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(config)
                if f.name in type(self).model_fields}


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
                                               "top_k": tuple(str(k) for k in range(1, 65)),
                                               "pairs": ("sides", "any"),
                                               "guard": ("true", "false"),
                                               "wrinkle": ("true", "false")}


class LearnedOptions(TypedDict, total=False):
    """The decision options a learned policy's name may set (LearnedPolicy's keywords)."""

    decision: Literal["an", "pn", "critic"]
    snap: bool
    avoid_repeats: bool
    tta: bool
    top_k: int
    pairs: Literal["sides", "any"]
    guard: bool
    wrinkle: bool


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
        options[key] = value if key in ("decision", "pairs") else int(value) \
            if key == "top_k" else value == "true"
    return base, cast(LearnedOptions, options)  # keys and values checked above


def needing_a_critic(options: Mapping[str, object]) -> list[str]:
    """The options set here that only a policy with a critic can take (its own merged with
    its name's): the critic's decision, its guard and the wrinkle pair."""
    return [what for what, wants in (("decision=critic", options.get("decision") == "critic"),
                                     ("guard=true", options.get("guard")),
                                     ("wrinkle=true", options.get("wrinkle"))) if wants]


def decision_fault(options: Mapping[str, object]) -> str | None:
    """Why these options do not go together, or None: the wrinkle pair is scored only when the
    critic decides."""
    decision = options.get("decision", "an")
    if options.get("wrinkle") and decision != "critic":
        return (f"wrinkle=true adds a pair for the critic to score: it needs decision=critic, "
                f"not decision={decision}")
    return None


def _known_policy(name: str) -> str:
    """Built-ins by name; learned checkpoints as learned/NAME@VERSION, with options (checked
    against the database when the job is created)."""
    from flatcell.policies import BUILTIN  # numpy and OpenCV: not for the CLI's start

    if name in BUILTIN:
        return name
    if name.startswith(LEARNED_PREFIX) and "@" in name:
        parse_learned(name)
        return name
    raise ValueError(f"unknown policy {name!r}; choose from {sorted(BUILTIN)} "
                     f"or a trained learned/NAME@VERSION")


class Fault(_Strict):
    """A fault drill before this operation (tests, rehearsals): ``nan`` corrupts the simulation
    (the step is unstable, the trial fails), ``unreachable`` makes the arms refuse the move (the
    policy tries again). Cells without fault drills refuse the job."""

    trial: int = Field(ge=0, le=INT32_MAX)
    step: int = Field(ge=0, le=INT32_MAX)
    kind: Literal["nan", "unreachable"] = "nan"


class GenerateParams(JobParams):
    """Render `count` seeded deformed fabrics into the labelling queue."""

    quota: ClassVar[Literal["images", "trials"] | None] = "images"
    quota_field: ClassVar[str | None] = "count"
    count: int = Field(ge=1, le=100_000)
    fabric: FabricCode = "I"
    tier: Tier = "buckles"
    shape: Shape = Field("square", description=SHAPE_HELP)
    seed_start: SeedStart = 0
    appearance: AppearanceSet = Field("clean", description=(
        "how the renders look (docs/perception.md): clean (white on black) or varied; the "
        "held-out sets are refused, these images are training data"))

    def units(self) -> int:
        return self.count

    @field_validator("appearance")
    @classmethod
    def _trainable(cls, v: str) -> str:
        return check_trainable(v)

    @model_validator(mode="after")
    def _seeds(self) -> GenerateParams:
        _seeds_fit(self.seed_start, self.count, "count")
        return self


class LabelOracleParams(GenerateParams):
    """Like generate, and the simulation oracle labels each image (source: oracle)."""


class EpisodeParams(JobParams):
    shardable: ClassVar[bool] = True
    quota: ClassVar[Literal["images", "trials"] | None] = "trials"
    quota_field: ClassVar[str | None] = "trials"
    policy: PolicyName
    trials: int = Field(ge=1, le=10_000)
    fabric: FabricCode = "I"
    tier: Tier = "buckles"
    shape: Shape = Field("square", description=SHAPE_HELP)
    max_ops: int = Field(10, ge=1, le=100)
    seed_start: SeedStart = 0
    fault: Fault | None = None
    appearance: AppearanceSet = Field("clean", description=(
        "how the simulated camera's picture looks, drawn per trial from its seed "
        "(docs/perception.md)"))
    do_no_harm: bool = Field(False, description=DO_NO_HARM_HELP)

    @model_validator(mode="after")
    def _seeds(self) -> EpisodeParams:
        _seeds_fit(self.seed_start, self.trials, "trials")
        return self

    @field_validator("policy")
    @classmethod
    def _policy(cls, v: str) -> str:
        return _known_policy(v)

    def units(self) -> int:
        return self.trials

    def learned_policies(self) -> list[str]:
        return [self.policy]

    def fault_before(self, trial: int) -> Fault | None:
        """The fault drill of this trial, if it has one."""
        return self.fault if self.fault is not None and self.fault.trial == trial else None


class FlattenParams(EpisodeParams):
    """Run a policy on `trials` seeded starts, each to 95% coverage or `max_ops` operations."""

    do_no_harm: bool = Field(True, description=DO_NO_HARM_HELP)  # a cell at work: on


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

    @field_validator("appearance")
    @classmethod
    def _trainable(cls, v: str) -> str:
        return check_trainable(v)

    @property
    def exploration_trials(self) -> int:
        """The first trials, which add N(0, sigma_px²) px to each coordinate."""
        return int(round(self.explore_fraction * self.trials))


class EvaluateParams(JobParams):
    """The paper's protocol: every policy on the same stored seeds, per fabric type."""

    shardable: ClassVar[bool] = True
    quota: ClassVar[Literal["images", "trials"] | None] = "trials"
    quota_field: ClassVar[str | None] = "seeds"  # one policy on one fabric: its seeds
    policies: list[PolicyName] = Field(min_length=1, max_length=16)
    fabrics: list[FabricCode] = Field(default_factory=lambda: list[FabricCode](["I"]),
                                      min_length=1)
    tier: Tier = "buckles"
    shape: Shape = Field("square", description=SHAPE_HELP)
    seed_list: Annotated[Text, Field(min_length=1, max_length=64)] = "table2"
    seeds: int | None = Field(None, ge=1, le=10_000, description="use only the first N seeds")
    max_ops: int = Field(10, ge=1, le=100)
    appearance: AppearanceSet = Field("clean", description=(
        "how the simulated camera's picture looks, drawn per trial from its seed; the held-out "
        "sets measure robustness (docs/perception.md)"))
    perception: Literal["auto", "white-on-black"] = Field("auto", description=(
        "auto: against the cell's background model when it has one; white-on-black: the "
        "paper's pipeline always (the old pipeline, for comparison)"))
    do_no_harm: bool = Field(False, description=DO_NO_HARM_HELP + " (off: the paper's "
                             "protocol, every trial to 95% or max_ops)")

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

    def seeds_of(self, stored: list[int]) -> list[int]:
        """The seeds its trials run on: the stored list's, or its first `seeds`."""
        return stored[: self.seeds or None]

    def trials_over(self, stored_seeds: int) -> int:
        """Its trials, on a seed list of this many seeds."""
        return len(self.policies) * len(self.fabrics) * min(self.seeds or stored_seeds,
                                                            stored_seeds)

    def units(self) -> int:
        # Until its seed list is read (flatcell.jobs.validation), all it knows: `seeds`.
        return len(self.policies) * len(self.fabrics) * (self.seeds or 0)

    def learned_policies(self) -> list[str]:
        return list(self.policies)


class TrainParams(JobParams):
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

    def units(self) -> int:
        return self.pn_epochs + self.an_epochs


class ExecuteLabelParams(JobParams):
    """Internal (queued by the annotation service, never by clients): carry out a submitted
    label on the simulated cell from its image's start, one operation."""

    internal: ClassVar[bool] = True
    annotation_id: int = Field(ge=1, le=2**63 - 1)


# An rl job's critic pre-training when it leaves pretrain_epochs to the worker (null) and the
# parent has no critic (round 1); a parent with a critic (round 2) continues without.
ROUND1_PRETRAIN_EPOCHS = 30


class RLParams(JobParams):
    """One round of joint RL (paper §3.3) from a learned policy and the tuples of collect jobs;
    registers learned/NAME@VERSION whose parent is ``parent``."""

    parent: PolicyName = Field(description="the learned/NAME@VERSION the round starts from")
    collect_jobs: list[Annotated[int, Field(ge=1, le=INT32_MAX)]] = Field(
        min_length=1, max_length=64, description="the collect jobs whose steps are the data")
    name: str = Field("rl", min_length=1, max_length=48, pattern=r"^[A-Za-z0-9_-]+$")
    pretrain_epochs: int | None = Field(
        None, ge=0, le=1000, description="critic pre-training on the exploration tuples; "
        f"null: {ROUND1_PRETRAIN_EPOCHS} for a parent without a critic (round 1), 0 when the "
        "round starts from the parent's critic (round 2)")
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

    def units(self) -> int:  # pre-training's length is known once the parent is loaded
        return (self.pretrain_epochs or 0) + self.joint_epochs

    def learned_policies(self) -> list[str]:
        return [self.parent]


# Kinds only the core queues (POST /api/jobs refuses them); workers run them first.
INTERNAL_KINDS: dict[str, type[JobParams]] = {"execute-label": ExecuteLabelParams}


KINDS: dict[str, type[JobParams]] = {
    "train": TrainParams,
    "generate": GenerateParams,
    "flatten": FlattenParams,
    "collect": CollectParams,
    "evaluate": EvaluateParams,
    "label-oracle": LabelOracleParams,
    "rl": RLParams,
}


def _problems(exc: ValidationError) -> str:
    return "; ".join(
        f"{'.'.join(str(p) for p in e['loc']) or 'params'}: "
        f"{e['msg'].removeprefix('Value error, ')}"
        for e in exc.errors()
    )


def parse_params(kind: str, params: dict) -> JobParams:
    """A client's params as the kind's model (defaults filled in), or InvalidInput naming every
    problem. Internal kinds are not a client's to ask for: an unknown kind here."""
    model = KINDS.get(kind)
    if model is None:
        raise InvalidInput(f"unknown job kind {kind!r}; choose from {sorted(KINDS)}")
    try:
        return model.model_validate(params)
    except ValidationError as exc:
        raise InvalidInput(f"invalid {kind} params: {_problems(exc)}") from None


def validate_params(kind: str, params: dict) -> dict:
    """The params as stored (defaults filled in), or InvalidInput naming every problem."""
    return parse_params(kind, params).model_dump(mode="json")


def parse_stored(kind: str, params: dict) -> JobParams:
    """A stored job's params as its kind's model, internal kinds included: what a runner gets.
    A field added since the job was stored takes its default here, and only here."""
    model = KINDS.get(kind) or INTERNAL_KINDS.get(kind)
    if model is None:
        raise InvalidInput(f"unknown job kind {kind!r}")
    try:
        return model.model_validate(params)
    except ValidationError as exc:
        raise InvalidInput(f"the stored {kind} params are no longer valid: "
                           f"{_problems(exc)}") from None
