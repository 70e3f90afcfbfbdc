"""SQLAlchemy 2 table models: the system of record. API schemas live in backend/api/schemas.py."""

from __future__ import annotations

import datetime as dt
import enum

from sqlalchemy import (
    CheckConstraint,
    DateTime,
    Enum,
    Float,
    ForeignKey,
    Index,
    Integer,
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

    image: Mapped[Image] = relationship()
    annotator: Mapped[Annotator] = relationship(foreign_keys=[annotator_id])
    left: Mapped[Candidate | None] = relationship(foreign_keys=[left_candidate_id])
    right: Mapped[Candidate | None] = relationship(foreign_keys=[right_candidate_id])

