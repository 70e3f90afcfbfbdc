"""Request and response bodies, kept apart from the table models."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, StrictInt, StrictStr

from flatcell.db.models import AnnotationKind, AnnotationSource, JobStatus, Review, Role, Side
from flatcell.evaluation import Figures
from flatcell.fields import Id, Index, Text
from flatcell.jobs.params import KINDS
from flatcell.seedlists import MAX_SEEDS, SEED_LIMIT

T = TypeVar("T")

# The database stores naive UTC; the API says so: timestamps go out with an explicit offset.
UTCDatetime = Annotated[
    dt.datetime,
    PlainSerializer(lambda d: (d if d.tzinfo else d.replace(tzinfo=dt.UTC)).isoformat(),
                    return_type=str),
]


class ListOf(BaseModel, Generic[T]):
    data: list[T]
    count: int


class ORM(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class StrictBody(BaseModel):
    """A request body: strict types. "5", 5.0 and true are not integers, "1.5" and true are not
    numbers (an integer is), 1 and "yes" are not booleans, 5 is not text; each is a 422 naming
    the field, not coerced. An enum field takes its values' strings (JSON has no enums).
    Query and path parameters arrive as text and are parsed as before (docs/api-limits.md)."""

    model_config = ConfigDict(strict=True)


class AnnotatorPublic(ORM):
    id: int
    name: str
    role: Role


class CandidatePublic(ORM):
    id: int
    x: int
    y: int
    side: Side


class ImagePublic(ORM):
    id: int
    sha256: str
    source: str
    original_name: str | None
    width: int
    height: int
    coverage: float
    mask_area_px: int
    full_area_px: int
    centroid_x: float
    centroid_y: float
    created_at: UTCDatetime
    outline: list[list[list[int]]] | None = Field(None, description=(
        "the fabric mask's outline as perception found it: polygons of [x, y] pixels"))
    refusal: str | None = Field(None, description=(
        "why perception would not act on this picture (the confidence check), or null"))
    appearance: dict | None = Field(None, description=(
        "how a simulated render looked (docs/perception.md); null: clean or a camera's"))
    png_url: str = ""


class ImageWithCandidates(ImagePublic):
    candidates: list[CandidatePublic]


class UploadedImage(ImagePublic):
    created: bool = Field(description="false when the same bytes were uploaded before")


class SuggestionPublic(StrictBody):
    """A policy's pair for the image (pre-annotation): Enter accepts it."""

    policy: Text = Field(min_length=1, max_length=200,
                         description="the suggesting policy, learned/NAME@VERSION")
    left_candidate_id: Id
    right_candidate_id: Id


class Task(BaseModel):
    """One leased image to label."""

    lease_token: str
    lease_expires_at: UTCDatetime
    image: ImageWithCandidates
    suggestion: SuggestionPublic | None = Field(
        None, description="the suggester policy's pair (FLATCELL_SUGGESTER), if one is set")


class ProgressPublic(BaseModel):
    labelled: int
    skipped: int
    remaining: int
    total_images: int


class NextRequest(StrictBody):
    exclude: list[Id] = Field(default_factory=list, max_length=16,
                               description="image ids the page already holds (prefetch)")


class NextResponse(BaseModel):
    task: Task | None
    progress: ProgressPublic


class LabelRequest(StrictBody):
    lease_token: Text = Field(min_length=1, max_length=64)
    left_candidate_id: Id
    right_candidate_id: Id
    lead_time_s: float | None = Field(None, ge=0, le=86400,
                                      description="seconds the image was on screen")
    suggestion: SuggestionPublic | None = Field(
        None, description="the suggestion the page showed: the label records its policy and "
        "whether it was accepted, moved or replaced")


class SkipRequest(StrictBody):
    lease_token: Text = Field(min_length=1, max_length=64)
    reason: Text = Field(min_length=1, max_length=500)
    lead_time_s: float | None = Field(None, ge=0, le=86400)


class AnnotationPublic(ORM):
    id: int
    image_id: int
    annotator_id: int
    kind: AnnotationKind
    source: AnnotationSource
    left_candidate_id: int | None
    right_candidate_id: int | None
    left: CandidatePublic | None
    right: CandidatePublic | None
    skip_reason: str | None
    lead_time_s: float | None
    created_at: UTCDatetime
    undone_at: UTCDatetime | None
    review: Review
    review_note: str | None
    suggested_by: str | None = None
    suggestion_outcome: str | None = Field(None, description="accepted, moved (each changed "
                                           "point within 1.5 candidate spacings) or replaced")
    suggestion_moved_px: float | None = None
    execution_url: str | None = Field(None, description="where the label's execution on the "
                                      "simulated cell appears (labels on simulated images)")


class ExecutionPublic(BaseModel):
    """A label carried out on the simulated cell from its image's start (one operation)."""

    annotation_id: int
    image_id: int
    status: str = Field(description="queued, running, done, failed, or cancelled (the label "
                        "was undone before a worker began)")
    coverage_before: float | None
    coverage_after: float | None
    reward: float | None
    stop_reason: str | None
    error: str | None
    created_at: UTCDatetime
    finished_at: UTCDatetime | None
    before_url: str | None
    after_url: str | None


class LabellerPublic(BaseModel):
    """One demonstrator's figures (the dashboard's labellers panel)."""

    annotator: AnnotatorPublic
    labels: int
    skips: int
    median_lead_time_s: float | None
    shared_images: int = Field(description="their labelled images another person labelled too")
    pair_agreement: float | None = Field(description="of those, the share where both chose "
                                         "exactly the same candidate pair")
    mean_point_distance_px: float | None = Field(description="mean distance of their points "
                                                 "from the other labellers' on those images")
    oracle_images: int = Field(description="their labelled images the simulation oracle labelled")
    oracle_agreement: float | None
    oracle_distance_px: float | None
    executed: int = Field(description="their labels executed on the simulated cell")
    mean_reward: float | None
    suggested: int = Field(description="labels made with a policy's suggestion shown")
    accepted: int
    moved: int
    replaced: int
    mean_moved_px: float | None


class ReviewerAnnotator(BaseModel):
    """Someone whose labels a supervisor may review, with how many of them wait for a verdict."""

    annotator: AnnotatorPublic
    labels: int = Field(description="live labels (not undone), every source")
    pending: int = Field(description="of those, not yet reviewed")


class UndoResponse(BaseModel):
    undone: AnnotationPublic
    task: Task | None
    progress: ProgressPublic | None = Field(None, description="your counts after the undo")


class ReviewRequest(StrictBody):
    verdict: Review = Field(strict=False)
    note: Text | None = Field(None, max_length=2000)


class KeyCreate(StrictBody):
    name: Text = Field(min_length=1, max_length=64)
    role: Role = Field(strict=False)


class KeyCreated(BaseModel):
    annotator: AnnotatorPublic
    key: str = Field(description="shown once; only its hash is stored")
    prefix: str
    other_live_keys: list[str] = Field(default_factory=list, description=(
        "prefixes of the name's other keys not revoked: a name that already had one gets a "
        "second key for the same person (their labels count together); revoke the old one "
        "if this replaces it"))


class KeyPublic(ORM):
    """A key as the admin's keys page lists it: never the key itself, nor its hash."""

    prefix: str
    annotator: AnnotatorPublic
    created_at: UTCDatetime
    revoked_at: UTCDatetime | None
    last_used_at: UTCDatetime | None = Field(
        description="the last request with this key, to the minute; null: never used")


class Health(BaseModel):
    status: str
    database: str
    version: str


class JobCreate(StrictBody):
    kind: str = Field(description=", ".join(sorted(KINDS)[:-1]) + " or " + sorted(KINDS)[-1],
                      json_schema_extra={"enum": [k for k in sorted(KINDS)]})
    params: dict = Field(default_factory=dict, description="the kind's parameters "
                         "(flatcell.jobs.params), as strictly typed as the body; an unknown or "
                         "invalid one is a 422 naming it")
    priority: int = Field(0, ge=-100, le=100)


class JobKindPublic(BaseModel):
    kind: str
    description: str
    internal: bool = Field(description="queued by the system, not offered in forms")
    params_schema: dict = Field(description="JSON schema of the kind's params, as POST "
                                "/api/jobs validates them, every default filled in")


class JobPublic(ORM):
    id: int
    kind: str
    params: dict
    status: JobStatus
    priority: int
    progress_done: int
    progress_total: int
    error: str | None
    attempts: int
    cancel_requested: bool
    worker_id: str | None
    created_at: UTCDatetime
    started_at: UTCDatetime | None
    finished_at: UTCDatetime | None
    result: dict | None
    shards: int = 0  # > 0: run as this many shards (child jobs) by any workers
    parent_id: int | None = None  # a shard: the job it is part of
    shard_range: list[int] | None = None  # a shard: [first, end) of the job's trial indices


class StepPublic(ORM):
    id: int
    index: int
    status: str
    coverage_before: float
    coverage_after: float | None
    action_px: list[float]
    action_table_m: list[list[float]] | None
    noise_px: list[float] | None
    reward: float | None
    peak_force_n: float | None
    travel_m: float | None
    stop_reason: str | None
    error: str | None
    timings_s: dict | None
    before_url: str = ""
    after_url: str | None = None
    replay: bool = Field(False, description="a 3-D record of this step can be replayed")
    outline: list[list[list[int]]] | None = Field(None, description=(
        "the fabric mask's outline on the before image: polygons of [x, y] pixels"))
    outline_note: str | None = Field(None, description=(
        "what to know about that outline though it was acted on (e.g. completed: a print in "
        "the table's own colour, its pieces joined), or null"))
    refusal: str | None = Field(None, description=(
        "why perception would not act on the after image (the trial stopped there), or null"))


class TrialPublic(ORM):
    id: int
    job_id: int
    index: int
    policy: str
    policy_version: str
    fabric: str
    tier: str
    shape: str = Field("square", description="the cut piece (docs/starts.md)")
    seed: int
    status: str
    success: bool | None
    operations: int
    initial_coverage: float
    final_coverage: float | None
    appearance: dict | None = Field(None, description=(
        "how the simulated camera's picture looked (docs/perception.md); null: clean"))
    refusal: str | None = Field(None, description=(
        "status refused: why perception would not act on the picture; status stopped: why "
        "the trial was stopped to do no harm (docs/starts.md)"))


class TrialWithSteps(TrialPublic):
    steps: list[StepPublic]


class _EvaluationKey(ORM):
    job_id: int
    policy: str
    policy_version: str
    fabric: str
    tier: str
    shape: str = Field("square", description="the cut piece (docs/starts.md)")
    seed_list: str


class EvaluationPublic(Figures, _EvaluationKey):  # its Table 2 figures: flatcell.evaluation
    max_ops: int
    created_at: UTCDatetime


class EvaluationFigures(Figures):
    """Table 2 figures of the trials of one or more stored rows, pooled over trials."""

    model_config = ConfigDict(from_attributes=True)
    rows: int = Field(description="stored evaluation rows pooled: the latest of each fabric, "
                                  "tier and shape that passed the filters")


class Table2Row(EvaluationFigures):
    policy: str


class ByFabricRow(BaseModel):
    policy: str
    cells: dict[str, EvaluationFigures] = Field(
        description="by fabric code; a fabric the policy was not evaluated on is absent")


class ByFabric(BaseModel):
    """Figure 14: final success by policy and fabric type."""

    fabrics: list[str] = Field(description="the fabric codes in order: I, II, III, IV, …")
    data: list[ByFabricRow]
    count: int


class EvaluationFilters(BaseModel):
    """The values the evaluation tables can be filtered by, over every stored row."""

    policy: list[str]
    fabric: list[str]
    tier: list[str]
    shape: list[str]
    stored_rows: int


class RGB(BaseModel):
    r: int = Field(ge=0, le=255)
    g: int = Field(ge=0, le=255)
    b: int = Field(ge=0, le=255)


class Colours(BaseModel):
    left: RGB = Field(description="the left arm's points")
    right: RGB = Field(description="the right arm's points")
    pair_line: RGB = Field(description="the line between the two chosen points")


class UiConfig(BaseModel):
    """What a page needs to draw images and points as the server makes them."""

    image_size: int = Field(description="working images, step images and action_px: pixels a side")
    candidate_spacing_px: int
    center_band_px: int
    colours: Colours


class WorkerPublic(ORM):
    id: str
    host: str
    pid: int
    started_at: UTCDatetime
    heartbeat_at: UTCDatetime
    job_id: int | None
    job_internal: bool = Field(False, description=(
        "the job is one flatcell queued itself (a demonstrator's label executed on the "
        "simulated cell), which GET /api/jobs does not list"))
    viewer_url: str | None = Field(description="where the worker's viewer listens (for the API)")
    viewer_path: str | None = Field(None, description="the viewer through the API's proxy")
    alive: bool = False
    replay_trial_id: int | None = Field(None, description="the trial its viewer replays now "
                                        "(asked by POST /api/workers/{id}/replay); null: live")
    replay_step_index: int | None = Field(None, description="the step replayed; null: all")


class ReplayRequest(StrictBody):
    model_config = ConfigDict(strict=True, extra="forbid")
    trial_id: Id
    step_index: Index | None = Field(None, description="one step; none: the whole trial")


class ReplayAccepted(BaseModel):
    worker_id: str
    trial_id: int
    step_index: int | None
    steps: int


class PolicyPublic(BaseModel):
    name: str
    version: str
    kind: str  # builtin or learned
    checkpoint: str | None = None
    config: dict | None = None
    summary: dict | None = None
    created_at: UTCDatetime | None = None


class MetricPoint(BaseModel):
    network: str
    name: str
    epoch: int
    value: float


class SeedListCreate(StrictBody):
    """Strict types: "5", 5.0 and true are refused, not coerced; the values are checked by
    flatcell.seedlists (range, duplicates, name)."""

    model_config = ConfigDict(strict=True, extra="forbid")
    name: StrictStr = Field(description="1 to 64 of A-Z a-z 0-9 _ . -",
                            json_schema_extra={"pattern": r"^[A-Za-z0-9_.-]{1,64}$"})
    seeds: list[StrictInt] = Field(
        description="distinct seeds, 0 <= seed < 2**31, at most 100000",
        # Documents the rules flatcell.seedlists enforces (with messages that name the seed).
        json_schema_extra={"minItems": 1, "maxItems": MAX_SEEDS, "uniqueItems": True,
                           "items": {"type": "integer", "minimum": 0,
                                     "maximum": SEED_LIMIT - 1}})


class SeedListSummary(BaseModel):
    name: str
    count: int


class SeedListPublic(SeedListSummary):
    seeds: list[int]


class CellStopRequest(StrictBody):
    model_config = ConfigDict(strict=True, extra="forbid")
    reason: Text = Field("", max_length=200, description="why (logged with who stopped)")
    worker_id: Text | None = Field(None, min_length=1, max_length=96,
                                   description="one worker's cell; none: every cell")


class CellStopAckPublic(BaseModel):
    worker_id: str
    job_id: int | None
    halted_at: UTCDatetime


class CellStopPublic(BaseModel):
    id: int
    created_at: UTCDatetime
    created_by: str | None = Field(description="the name of the key's owner who stopped")
    reason: str
    worker_id: str | None
    workers: list[str] = Field(description="the live workers the stop is for, when it was sent")
    acks: list[CellStopAckPublic] = Field(description="the workers that halted their arms")
