"""The container files name what the code really has: command, flags, port, health path,
store path and settings.

No Docker engine runs in CI, so the image is never built here; instead the Dockerfile,
docker-compose.yml, .env.example and .dockerignore are read and checked against the CLI
parser, the settings model, the app's routes and pyproject.toml. The health-check
command itself is run against a real server.
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import os
import posixpath
import re
import shlex
import socket
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
import yaml
from fastapi.routing import APIRoute
from framegraph_service import Settings, create_app

from framegraph.cli import build_parser, cmd_serve

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # Starlette may ask for another httpx flavour
    from starlette.testclient import TestClient

REPO = Path(__file__).resolve().parent.parent
ENV_PREFIX = Settings.model_config["env_prefix"]


# ----------------------------------------------------------------------------- parsing
def _dockerfile() -> list[tuple[str, str]]:
    """``(INSTRUCTION, arguments)`` of the Dockerfile, continuation lines joined."""
    out: list[tuple[str, str]] = []
    pending = ""
    for raw in (REPO / "Dockerfile").read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if pending and line.startswith("#"):
            continue  # comments inside a continued instruction
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        full = (pending + line).strip()
        pending = ""
        instruction, _, args = full.partition(" ")
        out.append((instruction.upper(), args.strip()))
    assert not pending, "the Dockerfile ends inside a continued line"
    return out


def _all(instruction: str) -> list[str]:
    return [a for i, a in _dockerfile() if i == instruction]


def _one(instruction: str) -> str:
    found = _all(instruction)
    assert len(found) == 1, f"expected one {instruction}, found {found}"
    return found[0]


def _exec_form(args: str) -> list[str]:
    value = json.loads(args)
    assert isinstance(value, list) and all(isinstance(v, str) for v in value), args
    return value


def _env_instructions() -> dict[str, str]:
    env: dict[str, str] = {}
    for args in _all("ENV"):
        for token in shlex.split(args):
            key, eq, value = token.partition("=")
            assert eq, f"ENV {args!r}: use the KEY=value form"
            env[key] = value
    return env


def _compose() -> dict:
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def _service() -> dict:
    services = _compose()["services"]
    assert list(services) == ["framegraph"], services
    return services["framegraph"]


def _cmd() -> list[str]:
    return _exec_form(_one("CMD"))


def _serve_args():
    cmd = _cmd()
    try:
        return build_parser().parse_args(cmd[1:])
    except SystemExit:
        pytest.fail(f"the Dockerfile's CMD {cmd} is not a valid framegraph command line")


def _health_command() -> list[str]:
    args = _one("HEALTHCHECK")
    options, sep, command = args.partition("CMD ")
    assert sep, f"HEALTHCHECK {args!r} has no CMD"
    for opt in options.split():
        assert re.fullmatch(r"--(interval|timeout|start-period|start-interval|retries)=\S+",
                            opt), opt
    return _exec_form(command)


def _health_url(command: list[str]) -> str:
    """The URL the health check opens, ``{port}`` where it reads FRAMEGRAPH_PORT."""
    code = " ".join(command)
    m = re.search(r"""['"](https?://[^'"]+:)['"] \+ os\.environ\.get\('FRAMEGRAPH_PORT', """
                  r"""'(\d+)'\) \+ ['"](/[^'"]*)['"]""", code)
    if m:  # the port the service was given, default the setting's
        assert int(m.group(2)) == Settings.model_fields["port"].default
        return m.group(1) + "{port}" + m.group(3)
    urls = re.findall(r"""['"](https?://[^'"]+)['"]""", code)
    assert len(urls) == 1, command
    return urls[0]


def _routes(routes):
    for r in routes:
        inner = getattr(r, "original_router", None)  # newer FastAPI wraps included routers
        if inner is not None:
            yield from _routes(inner.routes)
        elif isinstance(r, APIRoute):
            yield r


def _store_path() -> str:
    return _env_instructions()["FRAMEGRAPH_STORE"]


# ----------------------------------------------------------------------------- Dockerfile
def test_base_image_is_slim_python_311():
    base = _all("FROM")
    assert base == ["python:3.11-slim"], base
    requires = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["requires-python"]
    assert requires.startswith(">=3.") and int(requires.split(".")[1]) <= 11, requires


def _commands(run: str) -> list[list[str]]:
    """The commands of a RUN, split at ``&&``."""
    commands, current = [], []
    for w in shlex.split(run):
        if w == "&&":
            commands.append(current)
            current = []
        else:
            current.append(w)
    commands.append(current)
    return commands


def _pip_installs() -> list[tuple[int, list[str]]]:
    """``(step index, tokens)`` of every ``pip install`` command of the Dockerfile."""
    return [(i, c) for i, (ins, a) in enumerate(_dockerfile()) if ins == "RUN"
            for c in _commands(a) if c[:2] == ["pip", "install"]]


def test_the_project_is_pip_installed_into_a_venv():
    steps = _dockerfile()
    runs = [a for i, a in steps if i == "RUN"]
    venvs = [r for r in runs if re.search(r"\bpython3? -m venv /opt/venv\b", r)]
    assert venvs, runs
    assert _env_instructions()["PATH"].startswith("/opt/venv/bin:"), _env_instructions()
    installs = _pip_installs()
    assert len(installs) == 2, installs  # the pinned dependencies, then the project
    at, tokens = installs[-1]
    targets = [t for t in tokens[2:] if not t.startswith("-")
               and tokens[tokens.index(t) - 1] not in ("-c", "--constraint")]
    assert targets == ["."], f"the project itself, not an editable or extra install: {tokens}"
    assert "-e" not in tokens and "--editable" not in tokens
    assert tokens[tokens.index("-c") + 1] == "constraints.txt"  # pinned versions only
    # "." is the copied source: the last WORKDIR before the install is where it was copied
    workdir = [a for ins, a in steps[:at] if ins == "WORKDIR"][-1]
    copies = [shlex.split(a) for ins, a in steps[:at] if ins == "COPY"]
    assert any(c[0] == "." and c[-1] in (".", "./", workdir, workdir + "/") for c in copies), \
        copies
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["name"] == "framegraph"
    # the CMD's executable is the console script that install creates
    assert project["scripts"][_cmd()[0]] == "framegraph.cli:main"


def test_dependencies_are_installed_in_a_layer_before_the_source_is_copied():
    steps = _dockerfile()
    (deps_at, deps), (project_at, _) = _pip_installs()
    source_copy = next(i for i, (ins, a) in enumerate(steps)
                       if ins == "COPY" and shlex.split(a)[0] == ".")
    assert deps_at < source_copy < project_at
    # only the pins are copied before the dependency layer, so source edits keep it cached
    early = [shlex.split(a) for ins, a in steps[:deps_at] if ins == "COPY"]
    assert early == [["constraints.txt", "./"]], early
    assert deps[deps.index("-r") + 1] == "constraints.txt" and "--no-deps" in deps


def _pins() -> dict[str, str]:
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, eq, version = line.partition("==")
            assert eq, f"constraints.txt pins exact versions: {line!r}"
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    return pins


def test_constraints_pin_every_runtime_dependency_within_its_range():
    from packaging.requirements import Requirement

    pins = _pins()
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    for spec in project["dependencies"]:
        req = Requirement(spec)
        name = re.sub(r"[-_.]+", "-", req.name).lower()
        assert name in pins, f"{req.name} is not pinned in constraints.txt"
        assert req.specifier.contains(pins[name]), (spec, pins[name])
    assert "framegraph" not in pins
    # no test-only tool in the image's pins
    for tool in ("pytest", "hypothesis", "ruff", "mypy", "schemathesis"):
        assert tool not in pins, tool


def test_constraints_is_in_the_build_context():
    patterns = [p.strip() for p in (REPO / ".dockerignore").read_text().splitlines()
                if p.strip() and not p.startswith("#")]
    assert not any(fnmatch.fnmatch("constraints.txt", p) for p in patterns)


def test_runs_as_a_non_root_user_after_the_install():
    steps = _dockerfile()
    users = [(i, a) for i, (ins, a) in enumerate(steps) if ins == "USER"]
    assert users, "the image must not run as root"
    index, user = users[-1]
    assert user.split(":")[0] not in ("root", "0"), user
    install = max(i for i, (ins, a) in enumerate(steps) if ins == "RUN" and "pip install" in a)
    assert index > install


def test_cmd_is_the_real_serve_command():
    cmd = _cmd()
    assert cmd[0] == "framegraph"
    args = _serve_args()
    assert args.command == "serve" and args.func is cmd_serve
    # no flags: FRAMEGRAPH_HOST / FRAMEGRAPH_PORT decide, so `docker run -e` can change them
    assert args.host is None and args.port is None, cmd
    settings = _image_settings()
    assert settings.host == "0.0.0.0"  # in the container; the host publishes it on loopback
    assert settings.port == 8000


def _image_settings() -> Settings:
    """The Settings the image's ENV gives (the FRAMEGRAPH_* variables of the Dockerfile)."""
    env = _env_instructions()
    fields = {k[len(ENV_PREFIX):].lower(): v for k, v in env.items()
              if k.startswith(ENV_PREFIX)}
    return Settings(**fields)


def test_no_token_is_baked_into_the_image_or_the_compose_file():
    assert not any(k in ("FRAMEGRAPH_TOKEN", "FRAMEGRAPH_READ_TOKEN")
                   for k in _env_instructions())
    dockerfile = (REPO / "Dockerfile").read_text()
    compose = (REPO / "docker-compose.yml").read_text()
    for text in (dockerfile, compose):
        assert "change-me" not in text
    # compose passes the token of .env and refuses to start without one
    env = _service()["environment"]
    assert re.fullmatch(r"\$\{FRAMEGRAPH_TOKEN:\?[^}]+\}", env["FRAMEGRAPH_TOKEN"]), env


def test_the_user_has_fixed_ids_and_owns_the_data_directory():
    args = {a.split("=")[0]: a.split("=")[1] for a in _all("ARG")}
    assert args.get("UID") == args.get("GID") == "10001", args
    run = next(a for i, a in _dockerfile() if i == "RUN" and "useradd" in a)
    assert '--uid "$UID"' in run and '--gid "$GID"' in run
    assert "chown framegraph:framegraph /data" in run
    readme = (REPO / "README.md").read_text()
    assert "10001" in readme and "bind" in readme.lower()


def test_expose_matches_the_served_port():
    assert _one("EXPOSE").split() == [str(_image_settings().port)]
    assert Settings.model_fields["port"].default == _image_settings().port


def test_store_is_in_the_volume():
    store = _store_path()
    volumes = _all("VOLUME")
    assert len(volumes) == 1
    paths = _exec_form(volumes[0]) if volumes[0].startswith("[") else volumes[0].split()
    assert paths == [posixpath.dirname(store)] == ["/data"], (paths, store)
    assert store == "/data/framegraph.db"
    assert Settings(store=store).store == store  # a valid value of the setting


def test_healthcheck_hits_a_real_route_on_the_served_port():
    command = _health_command()
    assert command[:2] == ["python", "-c"], command  # slim images have no curl
    url = urlsplit(_health_url(command).replace("{port}", str(_image_settings().port)))
    assert url.hostname == "127.0.0.1" and url.port == _image_settings().port, url
    app = create_app(Settings(store=":memory:"))
    gets = {r.path for r in _routes(app.routes) if "GET" in r.methods}
    assert url.path in gets, (url.path, sorted(gets))
    assert url.path == "/health"
    # the health check needs no token, even with a read token set
    app = create_app(Settings(store=":memory:", token="w", read_token="r"))
    with TestClient(app) as c:
        assert c.get(url.path).status_code == 200


def test_every_framegraph_variable_is_a_setting():
    texts = {name: (REPO / name).read_text()
             for name in ("Dockerfile", "docker-compose.yml", ".env.example")}
    used = {(name, v) for name, text in texts.items()
            for v in re.findall(rf"\b{ENV_PREFIX}[A-Z0-9_]+\b", text)}
    assert any(v == "FRAMEGRAPH_STORE" for _, v in used)
    assert any(v == "FRAMEGRAPH_TOKEN" for _, v in used)
    fields = set(Settings.model_fields)
    unknown = sorted((name, v) for name, v in used
                     if v[len(ENV_PREFIX):].lower() not in fields)
    assert not unknown, f"variables that are no setting: {unknown}"


# ----------------------------------------------------------------------------- compose
def test_compose_service():
    svc = _service()
    assert svc["build"] == "."
    assert svc["restart"] == "unless-stopped"
    assert svc["env_file"] in (".env", [".env"])
    env = svc.get("environment", {})
    if isinstance(env, list):
        env = dict(e.split("=", 1) for e in env)
    assert env.get("FRAMEGRAPH_STORE", _store_path()) == _store_path()


def test_compose_publishes_the_port_on_loopback():
    ports = _service()["ports"]
    assert len(ports) == 1
    parts = str(ports[0]).split(":")
    assert len(parts) == 3, f"publish with an explicit host address: {ports[0]}"
    host_ip, host_port, container_port = parts
    assert host_ip == "127.0.0.1" and host_port == "8000"
    assert container_port == _one("EXPOSE") == str(_image_settings().port)


def test_the_optional_viewer_port_maps_to_the_service():
    viewer = yaml.safe_load((REPO / "docker-compose.viewer.yml").read_text())
    assert list(viewer["services"]) == ["framegraph"]
    (port,) = viewer["services"]["framegraph"]["ports"]
    assert str(port).rsplit(":", 1)[1] == str(_image_settings().port)
    assert "docker-compose.viewer.yml" in (REPO / "docker-compose.yml").read_text()


def test_compose_mounts_the_named_volume_on_the_store_directory():
    compose = _compose()
    volumes = _service()["volumes"]
    assert len(volumes) == 1
    source, target = str(volumes[0]).split(":")[:2]
    assert source == "framegraph-data" and source in compose["volumes"]
    assert target == posixpath.dirname(_store_path())
    assert target in _exec_form(_one("VOLUME"))


def test_compose_healthcheck_is_the_images():
    test = _service()["healthcheck"]["test"]
    assert test[0] == "CMD" and test[1:] == _health_command(), test


# ----------------------------------------------------------------------------- scale-out compose
def _scale() -> dict:
    return yaml.safe_load((REPO / "docker-compose.scale.yml").read_text())


def _scale_replicas() -> dict[str, dict]:
    return {name: svc for name, svc in _scale()["services"].items()
            if name.startswith("replica")}


def test_scale_redis_is_durable_with_a_volume():
    compose = _scale()
    redis = compose["services"]["redis"]
    assert redis["image"].split(":")[0] in ("redis", "valkey/valkey")
    cmd = redis["command"]
    assert cmd[0] in ("redis-server", "valkey-server")
    flags = dict(zip(cmd[1::2], cmd[2::2], strict=False))
    assert flags["--appendonly"] == "yes" and flags["--appendfsync"] == "always"
    (volume,) = redis["volumes"]
    source, target = volume.split(":")[:2]
    assert source in compose["volumes"] and target == "/data"
    assert redis["healthcheck"]["test"][:2] == ["CMD", "redis-cli"]
    assert redis["restart"] == "unless-stopped"


def test_scale_has_three_replicas_on_the_shared_store():
    replicas = _scale_replicas()
    assert len(replicas) == 3
    for name, svc in replicas.items():
        env = svc["environment"]
        url = urlsplit(env["FRAMEGRAPH_STORE"])
        assert url.scheme == "redis" and url.hostname == "redis", (name, url)
        assert url.port == 6379 and url.path in ("/0", "")
        assert Settings(store=env["FRAMEGRAPH_STORE"]).store == env["FRAMEGRAPH_STORE"]
        assert svc["build"] == "." and svc["restart"] == "unless-stopped"
        assert svc["depends_on"]["redis"]["condition"] == "service_healthy"
        assert svc["healthcheck"]["test"][1:] == _health_command(), name
        assert "ports" not in svc, f"{name}: only the balancer is published"


def test_scale_balancer_config_names_every_replica():
    compose = _scale()
    balancer = compose["services"]["balancer"]
    assert balancer["image"].startswith("haproxy:")
    (mount,) = balancer["volumes"]
    source, target = mount.split(":")[:2]
    config = (REPO / source).resolve()
    assert config.is_file() and target == "/usr/local/etc/haproxy/haproxy.cfg"
    text = config.read_text()
    servers = re.findall(r"^\s*server\s+(\S+)\s+([\w.-]+):(\d+)", text, re.M)
    assert {host for _, host, _ in servers} == set(_scale_replicas())
    assert {port for _, _, port in servers} == {str(_serve_args().port or _image_settings().port)}
    health = re.search(r"option httpchk GET (\S+)", text)
    assert health and health.group(1) == urlsplit(_health_url(_health_command())).path
    assert re.search(r"default-server .*\bcheck\b", text)
    assert re.search(r"^\s*bind :(\d+)", text, re.M).group(1) == "8000"
    assert balancer["ports"] == ["127.0.0.1:8000:8000"]
    for name in _scale_replicas():
        assert balancer["depends_on"][name]["condition"] == "service_healthy"
    assert "/health" in " ".join(balancer["healthcheck"]["test"])


def test_scale_balancer_config_is_valid_for_haproxy(tmp_path):
    import shutil

    haproxy = shutil.which("haproxy")
    if haproxy is None:
        pytest.skip("haproxy is not installed")
    r = subprocess.run([haproxy, "-c", "-f", str(REPO / "deploy" / "haproxy.cfg")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr


def test_env_example():
    text = (REPO / ".env.example").read_text()
    lines = [line.strip() for line in text.splitlines()]
    assert "FRAMEGRAPH_TOKEN=change-me" in lines
    assert not any(line.startswith("FRAMEGRAPH_READ_TOKEN") for line in lines), \
        "the read token is documented commented out"
    assert any(re.fullmatch(r"#\s*FRAMEGRAPH_READ_TOKEN=.*", line) for line in lines)


def test_dockerignore_keeps_what_the_install_needs():
    patterns = [p.strip() for p in (REPO / ".dockerignore").read_text().splitlines()
                if p.strip() and not p.startswith("#")]
    for needed in (".venv", ".git", "*.db", "__pycache__", ".hypothesis", ".pytest_cache"):
        assert needed in patterns, needed
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    for path in ("pyproject.toml", project["readme"], "framegraph/__init__.py",
                 "framegraph/cli.py", "api/__init__.py", "api/app.py"):
        assert (REPO / path).exists(), path
        assert not any(fnmatch.fnmatch(path, p) or fnmatch.fnmatch(path.split("/")[0], p)
                       for p in patterns), f"{path} is excluded from the build context"


# ----------------------------------------------------------------------------- health check, run
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.server
def test_the_image_command_honours_host_and_port_and_passes_the_health_check(tmp_path):
    """The CMD under the image's ENV, with FRAMEGRAPH_HOST/PORT changed as `docker run -e`
    would: it serves there, and the HEALTHCHECK's Python (same variables) passes; down, fails.
    """
    port = _free_port()
    command = [sys.executable if c == "python" else c for c in _health_command()]
    env = {k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIX)}
    env.update({k: v for k, v in _env_instructions().items() if k.startswith(ENV_PREFIX)})
    env["FRAMEGRAPH_HOST"] = "127.0.0.1"  # the test binds loopback only
    env["FRAMEGRAPH_PORT"] = str(port)
    env["FRAMEGRAPH_STORE"] = str(tmp_path / "framegraph.db")
    env["PYTHONPATH"] = str(REPO)
    down = subprocess.run(command, capture_output=True, timeout=60, env=env)
    assert down.returncode != 0
    cmd = [sys.executable, "-m", "framegraph", *_cmd()[1:]]
    with open(tmp_path / "stderr.txt", "wb") as err:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=err)
        try:
            deadline = time.monotonic() + 60
            while True:
                assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()
                with contextlib.suppress(httpx.TransportError):
                    if httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).is_success:
                        break
                assert time.monotonic() < deadline, "the server did not come up"
                time.sleep(0.05)
            up = subprocess.run(command, capture_output=True, timeout=60, env=env)
            assert up.returncode == 0, up.stderr
            # the store named by FRAMEGRAPH_STORE is the one in use
            assert (tmp_path / "framegraph.db").exists()
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)
