"""SQLAlchemy 2 table models: the system of record. API schemas live in backend/api/schemas.py."""

from __future__ import annotations

import datetime as dt
import enum

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Enum,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


def utcnow() -> dt.datetime:
    """Naive UTC: stored the same way on SQLite and PostgreSQL, compared correctly in SQL."""
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


class Base(DeclarativeBase):
    pass


class Role(str, enum.Enum):
    demonstrator = "demonstrator"
    supervisor = "supervisor"
    client = "client"
    admin = "admin"


class Side(str, enum.Enum):
    left = "left"
    right = "right"


class AnnotationKind(str, enum.Enum):
    label = "label"
    skip = "skip"


class AnnotationSource(str, enum.Enum):
    human = "human"
    oracle = "oracle"


class Review(str, enum.Enum):
    pending = "pending"
    accepted = "accepted"
    rejected = "rejected"


def _enum(cls: type[enum.Enum], name: str) -> Enum:
    # Stored as plain strings with a CHECK, so SQLite and PostgreSQL migrate alike.
    return Enum(cls, name=name, native_enum=False, create_constraint=True, length=16)


class FabricType(Base):
    """The paper's Table 3."""

    __tablename__ = "fabric_types"

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(4), unique=True)
    material: Mapped[str] = mapped_column(String(32))
    area_density_kg_m2: Mapped[float] = mapped_column(Float)
    thickness_mm: Mapped[float] = mapped_column(Float)
    shear_rigidity_n_mm: Mapped[float] = mapped_column(Float)
    young_modulus_mpa: Mapped[float] = mapped_column(Float)


class Annotator(Base):
    """A person or program that holds API keys: demonstrators, supervisors, clients, admins."""

    __tablename__ = "annotators"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[Role] = mapped_column(_enum(Role, "role"))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)

    keys: Mapped[list[ApiKey]] = relationship(back_populates="annotator")


class ApiKey(Base):
    """Only a SHA-256 of the key is stored; the prefix finds the row without scanning hashes."""

    __tablename__ = "api_keys"

    id: Mapped[int] = mapped_column(primary_key=True)
    annotator_id: Mapped[int] = mapped_column(ForeignKey("annotators.id", ondelete="CASCADE"))
    prefix: Mapped[str] = mapped_column(String(16), unique=True)
    key_hash: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    revoked_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    # when a request last came with this key, to the minute (flatcell.auth.LAST_USED_EVERY_S)
    last_used_at: Mapped[dt.datetime | None] = mapped_column(DateTime)

    annotator: Mapped[Annotator] = relationship(back_populates="keys")


class Image(Base):
    """A fabric image at working resolution, stored content-addressed by the upload's SHA-256."""

    __tablename__ = "images"

    id: Mapped[int] = mapped_column(primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    source: Mapped[str] = mapped_column(String(16))  # upload, import, synthetic, sim
    original_name: Mapped[str | None] = mapped_column(String(255))
    fabric_type_id: Mapped[int | None] = mapped_column(ForeignKey("fabric_types.id"))
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    mask_area_px: Mapped[int] = mapped_column(Integer)
    full_area_px: Mapped[int] = mapped_column(Integer)
    coverage: Mapped[float] = mapped_column(Float)
    centroid_x: Mapped[float] = mapped_column(Float)
    centroid_y: Mapped[float] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    # Live human labels, kept in step by the annotation service in the same transaction, so
    # that finding open images is an index range scan rather than a count per image.
    human_labels: Mapped[int] = mapped_column(Integer, default=0, server_default="0", index=True)
    # The current lease: one annotator at a time may hold an image.
    lease_token: Mapped[str | None] = mapped_column(String(32), index=True)
    leased_by: Mapped[int | None] = mapped_column(ForeignKey("annotators.id"))
    lease_started_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    lease_expires_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    # A simulated start (generate and label-oracle jobs): the cell resets to it again to
    # execute a submitted label (the execute-label job kind). None for camera images.
    sim_seed: Mapped[int | None] = mapped_column(Integer)
    sim_fabric: Mapped[str | None] = mapped_column(String(4))
    sim_tier: Mapped[str | None] = mapped_column(String(16))
    sim_shape: Mapped[str | None] = mapped_column(String(16))  # None: the square (before 0014)
    # How the picture looked (sim/appearance.py; None: the clean picture or a camera's), the
    # fabric mask's outline ([[x, y], ...] polygons) and why perception would not act on it.
    appearance: Mapped[dict | None] = mapped_column(JSON)
    outline: Mapped[list | None] = mapped_column(JSON)
    refusal: Mapped[str | None] = mapped_column(Text)

    candidates: Mapped[list[Candidate]] = relationship(
        back_populates="image", order_by="Candidate.id", cascade="all, delete-orphan"
    )
    fabric_type: Mapped[FabricType | None] = relationship()


class Candidate(Base):
    """One grid point on the fabric mask, for the left or the right arm."""

    __tablename__ = "candidates"
    __table_args__ = (UniqueConstraint("image_id", "x", "y"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id", ondelete="CASCADE"), index=True)
    x: Mapped[int] = mapped_column(Integer)
    y: Mapped[int] = mapped_column(Integer)
    side: Mapped[Side] = mapped_column(_enum(Side, "side"))

    image: Mapped[Image] = relationship(back_populates="candidates")


class Annotation(Base):
    """A label (two candidates) or a skip. Undo marks it undone; nothing is deleted."""

    __tablename__ = "annotations"
    __table_args__ = (
        # One live annotation per (image, annotator); undone ones stay for the record.
        Index(
            "uq_annotation_live",
            "image_id",
            "annotator_id",
            unique=True,
            sqlite_where=text("undone_at IS NULL"),
            postgresql_where=text("undone_at IS NULL"),
        ),
        CheckConstraint(
            "(kind = 'label' AND left_candidate_id IS NOT NULL AND right_candidate_id IS NOT NULL)"
            " OR (kind = 'skip' AND left_candidate_id IS NULL AND right_candidate_id IS NULL)",
            name="ck_annotation_kind_points",
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    image_id: Mapped[int] = mapped_column(ForeignKey("images.id", ondelete="CASCADE"), index=True)
    annotator_id: Mapped[int] = mapped_column(ForeignKey("annotators.id"), index=True)
    kind: Mapped[AnnotationKind] = mapped_column(_enum(AnnotationKind, "annotation_kind"))
    source: Mapped[AnnotationSource] = mapped_column(
        _enum(AnnotationSource, "annotation_source"), default=AnnotationSource.human
    )
    left_candidate_id: Mapped[int | None] = mapped_column(ForeignKey("candidates.id"))
    right_candidate_id: Mapped[int | None] = mapped_column(ForeignKey("candidates.id"))
    skip_reason: Mapped[str | None] = mapped_column(Text)
    lead_time_s: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    undone_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    review: Mapped[Review] = mapped_column(_enum(Review, "review"), default=Review.pending)
    review_note: Mapped[str | None] = mapped_column(Text)
    reviewed_by: Mapped[int | None] = mapped_column(ForeignKey("annotators.id"))
    # Pre-annotation: the policy whose pair the page showed (learned/NAME@V), that pair, and
    # what the demonstrator did with it: accepted, moved (each changed point within 1.5
    # candidate spacings) or replaced; the mean distance of the two points from it in px.
    suggested_by: Mapped[str | None] = mapped_column(String(200))
    suggested_left_id: Mapped[int | None] = mapped_column(ForeignKey("candidates.id"))
    suggested_right_id: Mapped[int | None] = mapped_column(ForeignKey("candidates.id"))
    suggestion_outcome: Mapped[str | None] = mapped_column(String(16))
    suggestion_moved_px: Mapped[float | None] = mapped_column(Float)

    image: Mapped[Image] = relationship()
    annotator: Mapped[Annotator] = relationship(foreign_keys=[annotator_id])
    left: Mapped[Candidate | None] = relationship(foreign_keys=[left_candidate_id])
    right: Mapped[Candidate | None] = relationship(foreign_keys=[right_candidate_id])
    execution: Mapped[LabelExecution | None] = relationship(back_populates="annotation")


class LabelExecution(Base):
    """A submitted label carried out on the simulated cell from its image's start (one
    operation, by an execute-label job): what the pull did, for the demonstrator and for
    weighting or filtering demonstrations by outcome."""

    __tablename__ = "label_executions"

    id: Mapped[int] = mapped_column(primary_key=True)
    annotation_id: Mapped[int] = mapped_column(
        ForeignKey("annotations.id", ondelete="CASCADE"), unique=True)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    # queued, running, done, failed; cancelled: its label was undone before a worker began
    status: Mapped[str] = mapped_column(String(16), default="queued")
    action_px: Mapped[list | None] = mapped_column(JSON)
    before_sha: Mapped[str | None] = mapped_column(String(64))
    after_sha: Mapped[str | None] = mapped_column(String(64))
    coverage_before: Mapped[float | None] = mapped_column(Float)
    coverage_after: Mapped[float | None] = mapped_column(Float)
    reward: Mapped[float | None] = mapped_column(Float)
    stop_reason: Mapped[str | None] = mapped_column(String(16))
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime)

    annotation: Mapped[Annotation] = relationship(back_populates="execution")



class JobStatus(str, enum.Enum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"

    @property
    def finished(self) -> bool:
        return self in (JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled)


class Job(Base):
    """A unit of work for a worker: the database is the queue (leases renewed by heartbeat)."""

    __tablename__ = "jobs"
    # Idempotency-Keys are scoped per creator: the same key from two clients is two jobs.
    __table_args__ = (Index("ix_jobs_claim", "status", "priority", "id"),
                      UniqueConstraint("created_by", "idempotency_key",
                                       name="uq_jobs_created_by_idempotency_key"))

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))
    params: Mapped[dict] = mapped_column(JSON)
    status: Mapped[JobStatus] = mapped_column(_enum(JobStatus, "job_status"),
                                              default=JobStatus.queued)
    priority: Mapped[int] = mapped_column(Integer, default=0)
    idempotency_key: Mapped[str | None] = mapped_column(String(128))
    request_hash: Mapped[str] = mapped_column(String(64))
    created_by: Mapped[int | None] = mapped_column(ForeignKey("annotators.id"))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    progress_done: Mapped[int] = mapped_column(Integer, default=0)
    progress_total: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    worker_id: Mapped[str | None] = mapped_column(String(96))
    lease_expires_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    result: Mapped[dict | None] = mapped_column(JSON)
    # Sharding: a trial-running job with many trials is split into child jobs (shards) that
    # any worker claims; the parent is never claimed itself and finishes with its last shard.
    parent_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    shard_range: Mapped[list | None] = mapped_column(JSON)  # [first, end) of the trial indices
    shards: Mapped[int] = mapped_column(Integer, default=0, server_default="0")


class JobRun(Base):
    """One claim of a job by a worker: the audit trail of attempts and takeovers."""

    __tablename__ = "job_runs"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    worker_id: Mapped[str] = mapped_column(String(96))
    started_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    ended_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    outcome: Mapped[str | None] = mapped_column(String(16))


class WorkerRow(Base):
    """A live worker process, as its heartbeat reports it (and its 3-D viewer, if any)."""

    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(96), primary_key=True)
    host: Mapped[str] = mapped_column(String(128))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    heartbeat_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    job_id: Mapped[int | None] = mapped_column(Integer)
    viewer_url: Mapped[str | None] = mapped_column(String(255))
    # A replay the dashboard asked this worker's viewer to play: the trial, one step of it or
    # all (None), and a counter the worker watches (each request bumps it, even a repeat).
    replay_trial_id: Mapped[int | None] = mapped_column(Integer)
    replay_step_index: Mapped[int | None] = mapped_column(Integer)
    replay_seq: Mapped[int] = mapped_column(Integer, default=0, server_default="0")


class Trial(Base):
    """One episode: a seeded start, a policy, up to max_ops operations."""

    __tablename__ = "trials"
    __table_args__ = (UniqueConstraint("job_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    policy: Mapped[str] = mapped_column(String(64))
    policy_version: Mapped[str] = mapped_column(String(32))
    fabric: Mapped[str] = mapped_column(String(4))
    tier: Mapped[str] = mapped_column(String(16))
    shape: Mapped[str] = mapped_column(String(16), default="square", server_default="square")
    seed: Mapped[int] = mapped_column(Integer)
    # running, done, failed (the cell became unstable), refused (the picture was not trusted)
    status: Mapped[str] = mapped_column(String(16), default="running")
    success: Mapped[bool | None] = mapped_column(Boolean)
    operations: Mapped[int] = mapped_column(Integer, default=0)
    initial_coverage: Mapped[float] = mapped_column(Float)
    final_coverage: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    appearance: Mapped[dict | None] = mapped_column(JSON)  # sim/appearance.py; None: clean
    refusal: Mapped[str | None] = mapped_column(Text)  # why the trial stopped (refused)

    steps: Mapped[list[Step]] = relationship(back_populates="trial", order_by="Step.index")


class Step(Base):
    """One operation, written once: unique per (trial, index)."""

    __tablename__ = "steps"
    __table_args__ = (UniqueConstraint("trial_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16))  # ok, failed
    before_sha: Mapped[str] = mapped_column(String(64))
    after_sha: Mapped[str | None] = mapped_column(String(64))
    coverage_before: Mapped[float] = mapped_column(Float)
    coverage_after: Mapped[float | None] = mapped_column(Float)
    action_px: Mapped[list] = mapped_column(JSON)  # [x_left, y_left, x_right, y_right]
    action_table_m: Mapped[list | None] = mapped_column(JSON)  # [[x, y, z] left, right]
    noise_px: Mapped[list | None] = mapped_column(JSON)
    reward: Mapped[float | None] = mapped_column(Float)
    peak_force_n: Mapped[float | None] = mapped_column(Float)
    travel_m: Mapped[float | None] = mapped_column(Float)
    stop_reason: Mapped[str | None] = mapped_column(String(16))
    error: Mapped[str | None] = mapped_column(Text)
    timings_s: Mapped[dict | None] = mapped_column(JSON)
    # The cell's snapshot after the step (cells with Snapshots; ~10 kB for the sim): a
    # takeover by any worker resumes here. Deferred: step listings do not load it.
    state: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    replay_file: Mapped[str | None] = mapped_column(String(255))  # 3-D record (sim.replay)
    outline: Mapped[list | None] = mapped_column(JSON)  # the before image's fabric mask outline
    outline_note: Mapped[str | None] = mapped_column(Text)  # e.g. completed (Perception's)
    refusal: Mapped[str | None] = mapped_column(Text)  # why its after image was not acted on
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)

    trial: Mapped[Trial] = relationship(back_populates="steps")


class StepBranch(Base):
    """Another pair tried from a step's before-state (a `collect` job's ``branches``, cells with
    snapshots only), then undone: the same state seen with several actions. Written in the
    step's transaction; the trial itself went on with the step's own action."""

    __tablename__ = "step_branches"
    __table_args__ = (UniqueConstraint("trial_id", "step_index", "branch"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), index=True)
    step_index: Mapped[int] = mapped_column(Integer)
    branch: Mapped[int] = mapped_column(Integer)  # 1, 2, … (0 is the step itself)
    status: Mapped[str] = mapped_column(String(16))  # ok, failed
    action_px: Mapped[list] = mapped_column(JSON)
    noise_px: Mapped[list] = mapped_column(JSON)  # from the step's chosen (noise-free) pair
    coverage_after: Mapped[float | None] = mapped_column(Float)
    reward: Mapped[float | None] = mapped_column(Float)
    after_sha: Mapped[str | None] = mapped_column(String(64))
    stop_reason: Mapped[str | None] = mapped_column(String(16))
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)


class SeedList(Base):
    """Fixed, stored seeds: every policy is evaluated on the same starts (paired comparisons)."""

    __tablename__ = "seed_lists"

    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    seeds: Mapped[list] = mapped_column(JSON)


class EvaluationRow(Base):
    """One row of the paper's Table 2: a policy on a fabric type over a seed list."""

    __tablename__ = "evaluation_rows"
    __table_args__ = (UniqueConstraint("job_id", "policy", "fabric"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    policy: Mapped[str] = mapped_column(String(64))
    policy_version: Mapped[str] = mapped_column(String(32))
    fabric: Mapped[str] = mapped_column(String(4))
    tier: Mapped[str] = mapped_column(String(16))
    shape: Mapped[str] = mapped_column(String(16), default="square", server_default="square")
    seed_list: Mapped[str] = mapped_column(String(64))
    trials: Mapped[int] = mapped_column(Integer)
    final_success_rate: Mapped[float] = mapped_column(Float)
    one_op_success_rate: Mapped[float] = mapped_column(Float)
    mean_operations: Mapped[float] = mapped_column(Float)
    std_operations: Mapped[float] = mapped_column(Float)
    min_operations: Mapped[int] = mapped_column(Integer)
    max_operations: Mapped[int] = mapped_column(Integer)
    # The least final − initial coverage of its trials (None: rows stored before 0014).
    worst_coverage_change: Mapped[float | None] = mapped_column(Float)
    max_ops: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)


class PolicyVersion(Base):
    """A learned checkpoint registered as a policy: `learned/<name>@<version>`."""

    __tablename__ = "policy_versions"
    __table_args__ = (UniqueConstraint("name", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer)
    checkpoint: Mapped[str] = mapped_column(String(255))  # relative to the data directory
    # The checkpoint file's SHA-256 and its format (flatcell.learning.train.CHECKPOINT_FORMAT);
    # None for versions registered before they were recorded.
    sha256: Mapped[str | None] = mapped_column(String(64))
    format_version: Mapped[int | None] = mapped_column(Integer)
    config: Mapped[dict] = mapped_column(JSON)
    summary: Mapped[dict | None] = mapped_column(JSON)  # final metrics, timings, dataset
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)

    @property
    def policy_name(self) -> str:
        return f"learned/{self.name}@{self.version}"


class TrainingMetric(Base):
    """One point of a training curve: a network's named metric at an epoch."""

    __tablename__ = "training_metrics"
    __table_args__ = (UniqueConstraint("policy_id", "network", "name", "epoch"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    policy_id: Mapped[int] = mapped_column(ForeignKey("policy_versions.id", ondelete="CASCADE"),
                                           index=True)
    network: Mapped[str] = mapped_column(String(16))  # pn, an (later: critic)
    name: Mapped[str] = mapped_column(String(32))  # train_loss, val_loss, val_outside, …
    epoch: Mapped[int] = mapped_column(Integer)
    value: Mapped[float] = mapped_column(Float)


class CellStop(Base):
    """A person's stop of the cells (`POST /api/cells/stop`, the dashboard's Stop button): who,
    when, why, and which worker's cell (None: every cell). Each worker that halted its arms for
    it acknowledges it (`CellStopAck`)."""

    __tablename__ = "cell_stops"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    created_by: Mapped[int | None] = mapped_column(ForeignKey("annotators.id"))
    reason: Mapped[str] = mapped_column(String(200))
    worker_id: Mapped[str | None] = mapped_column(String(96))
    creator: Mapped[Annotator | None] = relationship()
    acks: Mapped[list[CellStopAck]] = relationship(back_populates="stop",
                                                   order_by="CellStopAck.halted_at")


class CellStopAck(Base):
    """A worker halted its cell's arms for a stop (and cancelled the job it was running)."""

    __tablename__ = "cell_stop_acks"
    __table_args__ = (UniqueConstraint("stop_id", "worker_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    stop_id: Mapped[int] = mapped_column(ForeignKey("cell_stops.id", ondelete="CASCADE"),
                                         index=True)
    worker_id: Mapped[str] = mapped_column(String(96))
    job_id: Mapped[int | None] = mapped_column(Integer)
    halted_at: Mapped[dt.datetime] = mapped_column(DateTime, default=utcnow)
    stop: Mapped[CellStop] = relationship(back_populates="acks")
