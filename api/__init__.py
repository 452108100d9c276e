"""The framegraph REST service: ``create_app(settings)`` builds the FastAPI application."""

from .app import build_graph, create_app
from .settings import Settings

__all__ = ["create_app", "build_graph", "Settings"]
