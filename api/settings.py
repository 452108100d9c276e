"""Service settings, from ``FRAMEGRAPH_*`` environment variables or constructor arguments."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "PLACEHOLDER_TOKENS"]

# the placeholder of .env.example (and its obvious kin): a token anyone can read in the repo
PLACEHOLDER_TOKENS = frozenset({"change-me", "changeme", "change_me"})


class Settings(BaseSettings):
    """Every setting of the service; each is also ``FRAMEGRAPH_<NAME>`` in the environment.

    Examples
    --------
    >>> Settings(store=":memory:").store
    ':memory:'
    """

    model_config = SettingsConfigDict(env_prefix="FRAMEGRAPH_", extra="forbid")

    host: str = Field("127.0.0.1", description="Address to bind (loopback unless told otherwise).")
    port: int = Field(8000, ge=0, le=65535, description="TCP port.")
    store: str = Field("framegraph.db", description="SQLite store file; ':memory:' keeps "
                       "nothing; redis://host:port/db a Redis store shared by replicas.")
    token: SecretStr | None = Field(None, description="Bearer token required for every write.")
    read_token: SecretStr | None = Field(
        None, description="Bearer token required for reads too (the write token also reads).")
    token_file: Path | None = Field(
        None, description="File holding the write token (first line); keeps it out of the "
                          "environment and the process list.")
    read_token_file: Path | None = Field(None, description="File holding the read token.")
    cors_origins: list[str] = Field(default_factory=list,
                                    description="Allowed CORS origins; empty turns CORS off.")
    max_body_bytes: int = Field(256 * 1024 * 1024, gt=0,
                                description="Largest request body accepted, the .npy bodies "
                                            "of the geometry routes included (413 beyond).")
    max_json_bytes: int = Field(16 * 1024 * 1024, gt=0,
                                description="Largest body of any other content type, JSON "
                                            "included (413 beyond, before it is parsed).")
    header_timeout: float = Field(10.0, gt=0,
                                  description="Seconds a connection may take to send a "
                                              "request's headers (closed beyond).")
    body_timeout: float = Field(60.0, gt=0,
                                description="Seconds a request may take to send its body once "
                                            "its headers are in (closed beyond).")
    keep_alive_timeout: float = Field(5.0, gt=0,
                                      description="Seconds an idle kept-alive connection stays "
                                                  "open.")
    max_connections: int = Field(32_768, gt=0,
                                 description="Most open HTTP connections (lowered to the "
                                             "file-descriptor limit less 256); beyond, new "
                                             "ones wait in the kernel's listen queue until "
                                             "one closes, or evict the oldest that has not "
                                             "sent a request in 1 s (100 a second at most).")
    max_rows: int = Field(2_000_000, gt=0,
                          description="Most points, vectors, planes or pixels in one request.")
    max_batch: int = Field(10_000, gt=0, description="Most transforms in one batch request.")
    max_uploads: int = Field(16, gt=0, description=(
        "Most staged uploads (/transforms/uploads: batches above max_batch in parts) open "
        "at once."))
    max_upload_items: int = Field(50_000, gt=0, description=(
        "Most transforms staged in all open uploads together (a commit applies its upload "
        "in one write, holding the graph's write lock meanwhile: ~1 s per 20,000 transforms)."))
    upload_ttl: float = Field(300.0, gt=0, description=(
        "Seconds without a part after which an open upload is dropped."))
    max_frames: int = Field(100_000, gt=0, description="Most frames in the graph.")
    max_edges: int = Field(200_000, gt=0, description="Most edges in the graph.")
    max_samples: int = Field(12_000, gt=0, description=(
        "Most samples kept per dynamic edge, a cap on memory only (cache_duration bounds "
        "a history): the default holds 10 s at up to 1.2 kHz."))
    cache_bytes: int = Field(64 * 1024 * 1024, ge=0, description=(
        "Bound, in bytes, of the graph's cache of resolved lookups (oldest answers go "
        "first)."))
    cache_duration: float = Field(10.0, gt=0,
                                  description="Seconds of history kept per dynamic edge.")
    default_ttl: float | None = Field(None, gt=0,
                                      description="Default time-to-live of dynamic edges (s).")
    max_wait: float = Field(30.0, ge=0, description="Longest 'wait' a lookup may ask for (s).")
    max_dot_frames: int = Field(10_000, gt=0, description=(
        "Most frames GET /graph.dot answers (one document, not paged; GET /graph pages)."))
    demo: Literal["notes", "lab"] | None = Field(
        None, description="Demo frames loaded into an empty graph at start: 'notes' (the course "
        "notes' example; also 'true') or 'lab' (an arm, cameras, a table, joint motion).")
    demo_motion: bool = Field(True, description="With demo 'lab': play joint motion back "
                              "(50 Hz of stamped samples) while serving.")
    log_level: Literal["critical", "error", "warning", "info", "debug"] = Field(
        "info", description="Level of the service's log (one line per request at info).")
    log_format: Literal["text", "json"] = Field(
        "text", description="Log lines as text, or one JSON object per line.")
    metrics_token: SecretStr | None = Field(
        None, description="Bearer token that reads GET /metrics (and nothing else); the read "
        "and write tokens read it too. Unset: /metrics needs what every read needs.")
    metrics_max_edges: int = Field(1000, ge=0, description="Most dynamic edges given per-edge "
                                   "series in GET /metrics (the rest are counted only).")
    rosbridge_port: int | None = Field(
        None, ge=0, le=65535, description="Also serve the rosbridge protocol at / on this port "
        "(9090 by convention); it is always at /rosbridge on the main port.")
    ws_ping_interval: float = Field(20.0, gt=0, description="Seconds between the server's "
                                    "WebSocket pings (heartbeat).")
    ws_ping_timeout: float = Field(20.0, gt=0, description="Seconds a WebSocket client may "
                                   "leave a ping unanswered before it is closed.")
    ws_per_message_deflate: bool = Field(
        False, description="Accept WebSocket per-message compression when a client offers it "
        "(off: small JSON frames on a LAN cost more CPU compressed than they save).")
    stream_commit_delay: float = Field(
        0.001, ge=0, le=1.0, description="Longest a stream write waits for others to share "
        "its commit (s): group commit, one fsync for many acks. Only a write that came less "
        "than twice this after the one before it waits; an isolated write commits at once.")
    stream_change_window: int = Field(
        50_000, gt=0, description="Change records kept for 'since' resumes (about 0.5 KB each).")
    stream_max_lag: float = Field(
        10.0, gt=0, description="Seconds a subscriber may leave a message unread before the "
        "server closes it (code 1013).")
    stream_max_pending: int = Field(
        1000, gt=0, description="Unacknowledged publish messages per socket; beyond, the "
        "server stops reading that socket until acks catch up.")
    stream_max_subscriptions: int = Field(1000, gt=0,
                                          description="Subscriptions per socket.")
    stream_bench: bool = Field(False, description="Expose the bare WebSocket echo endpoint "
                               "/ws/echo (the benchmark's ceiling).")

    @field_validator("demo", mode="before")
    @classmethod
    def _demo_name(cls, value):
        # the old boolean setting: true means the notes demo, false none
        if isinstance(value, bool):
            return "notes" if value else None
        if isinstance(value, str) and value.strip().lower() in ("true", "1", "yes", "on"):
            return "notes"
        if isinstance(value, str) and value.strip().lower() in ("false", "0", "no", "off", ""):
            return None
        return value

    @field_validator("token", "read_token", "metrics_token")
    @classmethod
    def _not_blank(cls, value: SecretStr | None, info):
        # an empty token would let 'Authorization: Bearer' (no credential) through
        if value is not None and not value.get_secret_value().strip():
            raise ValueError(f"{info.field_name} is empty; give a token, or unset "
                             f"FRAMEGRAPH_{info.field_name.upper()} to run without one")
        if value is not None and value.get_secret_value().strip().lower() in PLACEHOLDER_TOKENS:
            raise ValueError(f"{info.field_name} is the placeholder {value.get_secret_value()!r} "
                             "of .env.example; set a long random secret, e.g. the output of "
                             "python -c 'import secrets; print(secrets.token_urlsafe(32))'")
        return value

    @model_validator(mode="after")
    def _token_files(self):
        for name in ("token", "read_token"):
            path = getattr(self, f"{name}_file")
            if path is None:
                continue
            if getattr(self, name) is not None:
                raise ValueError(f"both {name} and {name}_file are set; give one")
            try:
                text = Path(path).read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"{name}_file {path}: cannot be read ({exc})") from None
            lines = text.splitlines()
            value = lines[0].strip() if lines else ""
            if not value:
                raise ValueError(f"{name}_file {path} is empty; put the token on its first line")
            # through the field's own checks (blank, placeholder)
            setattr(self, name, type(self)._not_blank(SecretStr(value), _Info(name)))
        return self


class _Info:
    """The one attribute of pydantic's ValidationInfo that ``_not_blank`` reads."""

    def __init__(self, field_name: str):
        self.field_name = field_name
