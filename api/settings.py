"""Service settings, from ``FRAMEGRAPH_*`` environment variables or constructor arguments."""

from __future__ import annotations

from pathlib import Path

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
    store: str = Field("framegraph.db", description="SQLite store file; ':memory:' keeps nothing.")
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
    max_connections: int = Field(10_000, gt=0,
                                 description="Most open connections; a new one beyond closes "
                                             "the oldest that has not sent a request.")
    max_rows: int = Field(2_000_000, gt=0,
                          description="Most points, vectors, planes or pixels in one request.")
    max_batch: int = Field(10_000, gt=0, description="Most transforms in one batch request.")
    max_frames: int = Field(100_000, gt=0, description="Most frames in the graph.")
    max_edges: int = Field(200_000, gt=0, description="Most edges in the graph.")
    max_samples: int = Field(1000, gt=0, description="Most samples kept per dynamic edge.")
    cache_duration: float = Field(10.0, gt=0,
                                  description="Seconds of history kept per dynamic edge.")
    default_ttl: float | None = Field(None, gt=0,
                                      description="Default time-to-live of dynamic edges (s).")
    max_wait: float = Field(30.0, ge=0, description="Longest 'wait' a lookup may ask for (s).")
    demo: bool = Field(False, description="Load the course notes' example frames at start.")

    @field_validator("token", "read_token")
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
