"""Thin routers: parse, call :mod:`framegraph`, shape the answer."""
