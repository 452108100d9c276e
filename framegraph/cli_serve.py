"""``framegraph serve``: the REST service started from the command line.

The command's options that are settings (``--host``, ``--port``, ``--store``, the tokens,
the limits and timeouts, the log options, ``--rosbridge-port``) override the
``FRAMEGRAPH_*`` variables the service's ``Settings`` read; an invalid setting is one
line naming each problem. One process serves by default; ``--workers N`` (N > 1) needs a
shared Redis store and runs N worker processes, which read their settings from the
environment.

Notes
-----
A token given on the command line is readable by every user of the machine (``ps``);
before anything else, ``serve`` moves it into its own environment and re-executes itself
without it (:func:`_hide_tokens`). This is the one module of the command line that
imports the service (:mod:`framegraph_service`), and only inside :func:`cmd_serve`.
"""

from __future__ import annotations

import os
import sys

from .errors import InvalidInputError

__all__ = ["cmd_serve"]


# serve options that are settings, with their types (the command line overrides FRAMEGRAPH_*)
_SERVE_SETTINGS = ("host", "port", "store", "token", "token_file", "read_token",
                   "read_token_file", "max_body_bytes", "max_json_bytes", "header_timeout",
                   "body_timeout", "keep_alive_timeout", "max_connections", "log_level",
                   "log_format", "rosbridge_port")
_SECRET_OPTIONS = ("token", "read_token")


def _hide_tokens(args) -> None:
    """Re-run ``serve`` with ``--token``/``--read-token`` moved into the environment.

    A command line is readable by every user of the machine (``ps``, /proc/PID/cmdline);
    the environment of a process only by its user. ``exec`` replaces the command line
    (same process id) before the service starts. The files or the environment variables
    are still the better way: the token is visible for the few milliseconds until here.
    """
    given = {k: getattr(args, k) for k in _SECRET_OPTIONS if getattr(args, k) is not None}
    if not given or not getattr(args, "from_command_line", False):
        return
    env = dict(os.environ)
    env.update({f"FRAMEGRAPH_{k.upper()}": v for k, v in given.items()})
    argv = [sys.executable, "-m", "framegraph", "serve"]
    for key in _SERVE_SETTINGS:
        value = getattr(args, key, None)
        if value is not None and key not in _SECRET_OPTIONS:
            argv += [f"--{key.replace('_', '-')}", str(value)]
    if args.demo:
        argv += ["--demo", str(args.demo)]
    if getattr(args, "no_motion", False):
        argv.append("--no-motion")
    if getattr(args, "workers", None) is not None:
        argv += ["--workers", str(args.workers)]
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, argv, env)


def cmd_serve(args) -> int:
    _hide_tokens(args)
    from framegraph_service import Settings, create_app
    from framegraph_service.logs import configure_logging

    overrides = {}
    for key in _SERVE_SETTINGS:
        value = getattr(args, key, None)
        if value is not None:
            overrides[key] = value
    if args.demo:
        overrides["demo"] = args.demo
    if getattr(args, "no_motion", False):
        overrides["demo_motion"] = False
    try:
        settings = Settings(**overrides)
    except ValueError as exc:  # pydantic's ValidationError: one line per problem, joined
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'settings'}: {e['msg']}"
                             for e in getattr(exc, "errors", lambda: [])()) or str(exc)
        raise InvalidInputError(f"invalid settings: {problems}") from None
    configure_logging(settings.log_level, settings.log_format)
    from .store.redis_store import _redacted, is_redis_url

    shared = is_redis_url(settings.store)
    where = "in memory (nothing kept)" if settings.store == ":memory:" else \
        _redacted(settings.store) if shared else os.path.abspath(settings.store)
    workers = args.workers
    if workers is not None and workers < 1:
        raise InvalidInputError(f"--workers must be at least 1; got {workers}", field="workers")
    if workers is not None and workers > 1:
        if not shared:
            raise InvalidInputError(
                f"--workers {workers} needs a shared store (--store redis://host:port/db): "
                f"with {'no store' if settings.store == ':memory:' else 'an SQLite file'} "
                "each worker process would hold its own copy of the graph and never see "
                "the writes the other workers take", field="workers")
        # each worker (framegraph_service.workers) reads its settings from the environment
        for key, value in overrides.items():
            os.environ[f"FRAMEGRAPH_{key.upper()}"] = "true" if value is True else str(value)
        from .store.redis_store import RedisStore

        RedisStore(settings.store).close()  # fail here, in one line, if Redis is not there
        from framegraph_service.workers import port_taken, supervise

        for option, port in (("--port", settings.port),
                             ("--rosbridge-port", settings.rosbridge_port)):
            why = port and port_taken(settings.host, port)
            if why:
                raise InvalidInputError(
                    f"port {port} on {settings.host} is taken ({why}): another program "
                    "listens on it (the workers would share it with that program); stop it "
                    f"or choose another {option}", field=option.lstrip("-"))

        print(f"framegraph: serving on http://{settings.host}:{settings.port} with {workers} "
              f"worker processes (store: {where}; docs at /docs)", file=sys.stderr, flush=True)
        return supervise(workers)
    app = create_app(settings)
    print(f"framegraph {app.version}: serving on http://{settings.host}:{settings.port} "
          f"(store: {where}; docs at /docs)", file=sys.stderr, flush=True)
    if settings.rosbridge_port is not None:
        print(f"framegraph: rosbridge on ws://{settings.host}:{settings.rosbridge_port}/",
              file=sys.stderr, flush=True)
    from framegraph_service.server import serve

    # (uvicorn keeps the logging configure_logging set up: see framegraph_service.server)
    return serve(app, settings, log_level=settings.log_level)
