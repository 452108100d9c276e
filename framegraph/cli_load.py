"""``framegraph load`` and ``framegraph dump``: calibration files in and out.

* YAML is parsed with libyaml's ``CSafeLoader`` when PyYAML has it (several times faster
  than the pure-Python ``SafeLoader``, the fallback) and written with ``CSafeDumper``.
* A progress bar goes to standard error on long loads and dumps, when standard error is a
  terminal or ``--progress`` is given.
* ``--dry-run`` reads the file and the current graph and prints what would change (edges
  added, changed, unchanged; frames added, changed) without changing anything.
* Atomicity: into a store (``--store``) every transform of the file is one
  ``set_transforms`` call on the local graph, i.e. one store transaction, whatever its
  size. Into a service the file is one ``POST /transforms/batch`` when it fits; when the
  service refuses it for its ``max_batch`` or body-size limit (413 ``payload_too_large``),
  the transforms go through a staged upload (``/transforms/uploads``): parts within both
  limits, each checked as it arrives (its schema and transforms) and none applied, then one
  commit that applies them all in one store transaction, all or nothing (the tree rules,
  stamps and ``max_edges`` are checked there). Readers never see part of the transforms; a
  refused part or commit, or an interrupt, discards the upload and changes nothing. The
  file's frames (kinds, descriptions) are set after the transforms, one call each.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path

import numpy as np

from .errors import FrameGraphError, InvalidInputError, LimitExceededError

__all__ = ["read_calibration", "write_calibration", "yaml_loader", "Progress", "diff",
           "cmd_load", "cmd_dump", "CALIBRATION_FORMAT"]

CALIBRATION_FORMAT = "framegraph-calibration/1"
PROGRESS_MIN = 500   # fewer items than this: no bar unless --progress


def yaml_loader():
    """libyaml's ``CSafeLoader`` when PyYAML was built with it, else ``SafeLoader``.

    Examples
    --------
    >>> yaml_loader().__name__ in ("CSafeLoader", "SafeLoader")
    True
    """
    import yaml

    return getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _yaml_dumper():
    import yaml

    return getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class Progress:
    """A one-line progress bar on standard error (or nothing, when not ``enabled``).

    Examples
    --------
    >>> with Progress(10, "loading", enabled=False) as p:
    ...     p.update(10)
    >>> p.done
    10
    """

    def __init__(self, total: int, label: str, *, enabled: bool, stream=None, width: int = 30):
        self.total, self.label, self.enabled = max(int(total), 0), label, enabled
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.done = 0
        self._shown = -1

    def update(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        if not self.enabled or not self.total:
            return
        percent = self.done * 100 // self.total
        if percent == self._shown:
            return
        self._shown = percent
        filled = self.width * self.done // self.total
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total} {percent:3d}%")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.total and self._shown >= 0:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _progress(args, total: int, label: str) -> Progress:
    wanted = getattr(args, "progress", False)
    enabled = wanted or (total >= PROGRESS_MIN and sys.stderr.isatty())
    return Progress(total, label, enabled=enabled)


# ----------------------------------------------------------------------------- reading
def _parse(path: str, text: str):
    if path.endswith((".yaml", ".yml")):
        import yaml

        try:
            return yaml.load(text, Loader=yaml_loader())  # noqa: S506 - a safe loader
        except yaml.YAMLError as exc:
            raise InvalidInputError(f"{path}: not valid YAML: {exc}", field="file") from None
    try:
        return json.loads(text)
    except ValueError as exc:
        raise InvalidInputError(f"{path}: not valid JSON: {exc}", field="file") from None


def read_calibration(path: str, progress_for=None) -> tuple[list[dict], list[dict]]:
    """``(parent, child, Transform)`` items and frame entries of a calibration file.

    YAML or JSON, see ``docs/calibration-file.md``. Everything is checked before anything
    is applied; an error names the file and the entry. ``progress_for(total)`` may give
    a :class:`Progress` for the conversion of the entries.
    """
    from .wire import transform_from_wire

    data = _parse(path, Path(path).read_text())
    if not isinstance(data, dict) or not isinstance(data.get("transforms"), list):
        raise InvalidInputError(f"{path}: a calibration file is a mapping with a list "
                                "'transforms' (see docs/calibration-file.md)", field="file")
    entries = data["transforms"]
    bar = progress_for(len(entries)) if progress_for else Progress(0, "", enabled=False)
    items = []
    with bar:
        for i, t in enumerate(entries):
            if not isinstance(t, dict) or "parent" not in t or "child" not in t:
                raise InvalidInputError(f"{path}: transforms[{i}] needs 'parent' and 'child'",
                                        field=f"transforms[{i}]")
            if "stamp" in t or "ttl" in t:
                raise InvalidInputError(f"{path}: transforms[{i}] has a stamp or ttl; a "
                                        "calibration file holds static transforms only",
                                        field=f"transforms[{i}]")
            body = {k: v for k, v in t.items() if k not in ("parent", "child", "role")}
            try:
                item = {"parent": t["parent"], "child": t["child"],
                        "transform": transform_from_wire(body)}
                if t.get("role") is not None:  # "tree" (the default) or "redundant"
                    item["role"] = t["role"]
                items.append(item)
            except FrameGraphError as exc:
                raise type(exc)(f"{path}: transforms[{i}] ({t['parent']} -> {t['child']}): "
                                f"{exc.message}", **exc.details) from None
            bar.update()
    frames = data.get("frames") or []
    if not isinstance(frames, list):
        raise InvalidInputError(f"{path}: 'frames' must be a list", field="frames")
    for i, f in enumerate(frames):
        if not isinstance(f, dict) or not isinstance(f.get("name"), str):
            raise InvalidInputError(f"{path}: frames[{i}] needs a 'name'", field=f"frames[{i}]")
        extra = set(f) - {"name", "kind", "description"}
        if extra:
            raise InvalidInputError(f"{path}: frames[{i}] has unknown keys {sorted(extra)}; a "
                                    "frame has name, kind, description", field=f"frames[{i}]")
    implied = {}  # the kind each transform gives its frames, checked before anything is sent
    for parent, child, T in map(_ptc, items):
        implied[parent] = "image" if T.is_projection else "spatial"
        implied.setdefault(child, "spatial")
    for i, f in enumerate(frames):
        kind = f.get("kind", "spatial")
        if f["name"] in implied and implied[f["name"]] != kind:
            raise InvalidInputError(
                f"{path}: frames[{i}] declares {f['name']!r} {kind}, but its transforms make "
                f"it {implied[f['name']]}", field=f"frames[{i}].kind")
    return items, frames


def write_calibration(edges, frames, fmt: str, progress: Progress | None = None) -> str:
    """The calibration file (``yaml`` or ``json``) of the static ``edges`` and ``frames``."""
    entries = []
    bar = progress or Progress(0, "", enabled=False)
    with bar:
        for e in edges:
            if e["static"]:
                entry = {"parent": e["parent"], "child": e["child"], "matrix": e["matrix"],
                         "kind": e["kind"]}
                if e.get("role") == "redundant":
                    entry["role"] = "redundant"
                entries.append(entry)
            bar.update()
    data = {"format": CALIBRATION_FORMAT,
            "frames": [{"name": f["name"], "kind": f["kind"],
                        **({"description": f["description"]} if f.get("description") else {})}
                       for f in frames],
            "transforms": entries}
    if fmt == "yaml":
        import yaml

        return yaml.dump(data, Dumper=_yaml_dumper(), sort_keys=False)
    return json.dumps(data, indent=2) + "\n"


# ----------------------------------------------------------------------------- dry run
def _normalized(name: str) -> str:
    from .names import normalize_frame_name

    return normalize_frame_name(name)


def _ptc(item) -> tuple:
    """``(parent, child, transform)`` of a calibration item (a dict, or such a tuple)."""
    if isinstance(item, dict):
        return item["parent"], item["child"], item["transform"]
    return tuple(item[:3])


def diff(items: list, frames: list[dict], current_edges: list[dict],
         current_frames: list[dict]) -> dict[str, list]:
    """What loading ``items``/``frames`` would change in a graph of ``current_*`` (wire dicts).

    Returns lists ``added``, ``changed``, ``unchanged`` of ``(parent, child)`` and
    ``frames_added``, ``frames_changed`` of names.

    Examples
    --------
    >>> from framegraph import Transform
    >>> d = diff([("a", "b", Transform.from_translation([1, 0, 0]))], [], [], [])
    >>> d["added"]
    [('a', 'b')]
    """
    edges = {(e["parent"], e["child"]): e for e in current_edges}
    known = {f["name"]: f for f in current_frames}
    out: dict[str, list] = {"added": [], "changed": [], "unchanged": [], "frames_added": [],
                            "frames_changed": []}
    for parent, child, T in map(_ptc, items):
        key = (_normalized(parent), _normalized(child))
        e = edges.get(key)
        if e is None:
            out["added"].append(key)
        elif (e["static"] and e["kind"] == T.kind.value
              and np.allclose(np.asarray(e["matrix"], dtype=float), T.matrix, rtol=0,
                              atol=1e-12)):
            out["unchanged"].append(key)
        else:
            out["changed"].append(key)
    implied = {n for key in out["added"] for n in key}
    for f in frames:
        name = _normalized(f["name"])
        cur = known.get(name)
        if cur is None:
            if name not in implied:
                out["frames_added"].append(name)
        elif (f.get("kind", cur["kind"]) != cur["kind"]
              or ("description" in f and f["description"] != cur.get("description"))):
            out["frames_changed"].append(name)
    for parent, child in out["added"]:
        for name in (parent, child):
            if name not in known and name not in out["frames_added"]:
                out["frames_added"].append(name)
    return out


def format_diff(d: dict[str, list]) -> str:
    lines = [f"would add {len(d['added'])} edges, change {len(d['changed'])}, leave "
             f"{len(d['unchanged'])} unchanged; add {len(d['frames_added'])} frames, change "
             f"{len(d['frames_changed'])}"]
    for label, sign in (("added", "+"), ("changed", "~"), ("unchanged", "=")):
        lines += [f"  {sign} {p} -> {c}" for p, c in d[label]]
    lines += [f"  + frame {n}" for n in d["frames_added"]]
    lines += [f"  ~ frame {n}" for n in d["frames_changed"]]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- load
_BYTE_LIMITS = ("max_json_bytes", "max_body_bytes")
_PART_BYTES = 4 * 1024 * 1024  # a part's JSON when the service's byte limit is not known


def _load_remote(c, items: list, frames: list[dict], args) -> None:
    try:
        c.set_transforms(items)  # one atomic batch first: a refused file changes nothing
    except LimitExceededError as exc:
        limit, maximum = exc.details.get("limit"), exc.details.get("maximum")
        if limit not in ("max_batch", *_BYTE_LIMITS) or not isinstance(maximum, int) \
                or maximum < 1:
            raise
        if limit == "max_batch":
            _load_staged(c, items, maximum, _PART_BYTES, args)
        else:
            _load_staged(c, items, None, int(maximum * 0.9), args)
    for f in frames:
        c.add_frame(f["name"], f.get("kind", "spatial"), f.get("description"))


def _part_end(sizes: list[int], i: int, max_items: int | None, max_bytes: int) -> int:
    """The end of the part that starts at ``i``: at most ``max_items`` bodies and about
    ``max_bytes`` of JSON (at least one body)."""
    j, total = i, 32  # the envelope: {"transforms":[...]}
    while j < len(sizes) and (j == i or ((max_items is None or j - i < max_items)
                                         and total + sizes[j] <= max_bytes)):
        total += sizes[j]
        j += 1
    return j


def _load_staged(c, items: list, max_items: int | None, max_bytes: int, args) -> None:
    """Send ``items`` as a staged upload (parts within the service's item and byte
    limits, learnt from its 413s); commit them as one write."""
    from ._client_ops import _item_body, _json, _json_body, _none, _Request
    from ._writes import parse_items
    from .errors import ServiceUnavailableError

    bodies = [_item_body(it) for it in parse_items(items, False, False)]
    sizes = [len(_json_body(b)) + 1 for b in bodies]
    opened = c._send(_Request("POST", "/transforms/uploads", _json))
    path = f"/transforms/uploads/{opened['id']}"
    committed = False
    try:
        with _progress(args, len(bodies), "uploading") as bar:
            i = 0
            while i < len(bodies):
                j = _part_end(sizes, i, max_items, max_bytes)
                try:
                    c._send(_Request("POST", path, _json, content_type="application/json",
                                     body=_json_body({"transforms": bodies[i:j]})))
                except LimitExceededError as exc:  # a smaller part, if the limit says how
                    limit, maximum = exc.details.get("limit"), exc.details.get("maximum")
                    if limit == "max_batch" and isinstance(maximum, int) \
                            and 1 <= maximum < j - i:
                        max_items = maximum
                        continue
                    if limit in _BYTE_LIMITS and isinstance(maximum, int) \
                            and j - i > 1 and int(maximum * 0.9) < max_bytes:
                        max_bytes = int(maximum * 0.9)
                        continue
                    raise
                bar.update(j - i)
                i = j
        committed = True  # the commit closes the upload whatever its outcome
        try:  # one write of every item: give it time (47 us an item measured idle; 4x that)
            c._send(_Request("POST", path + "/commit", _json,
                             extra_timeout=max(30.0, 2e-4 * len(bodies))))
        except ServiceUnavailableError as exc:
            raise ServiceUnavailableError(
                f"the commit of {len(bodies)} transforms got no answer ({exc.message}); the "
                "service may still have applied them all (it applies all or none): check "
                "with 'framegraph dump' or GET /transforms before loading again",
                **exc.details) from None
    finally:
        if not committed:  # expired or gone already: nothing was applied either way
            with contextlib.suppress(FrameGraphError):
                c._send(_Request("DELETE", path, _none))


def cmd_load(args, client_factory, local_graph) -> int:
    items, frames = read_calibration(args.file, lambda n: _progress(args, n, "reading"))
    if args.store:
        graph, store = local_graph(args.store)
        try:
            if args.dry_run:
                from .wire import edge_to_wire, frame_to_wire

                print(format_diff(diff(items, frames, [edge_to_wire(e) for e in graph.edges()],
                                       [frame_to_wire(f) for f in graph.frames()])))
                return 0
            graph.set_transforms(items)  # one call: one store transaction, any size
            for f in frames:
                graph.add_frame(f["name"], f.get("kind", "spatial"), f.get("description"))
        finally:
            store.close()
    else:
        with client_factory(args) as c:
            if args.dry_run:
                print(format_diff(diff(items, frames, c.edges_raw(), c.frames_raw())))
                return 0
            _load_remote(c, items, frames, args)
    print(f"loaded {len(items)} transforms and {len(frames)} frames from {args.file}")
    return 0


def cmd_dump(args, client_factory, local_graph) -> int:
    from .wire import edge_to_wire, frame_to_wire

    if args.store:
        graph, store = local_graph(args.store)
        store.close()
        frames = [frame_to_wire(f) for f in graph.frames()]
        edges = [edge_to_wire(e) for e in graph.edges()]
    else:
        with client_factory(args) as c:
            frames, edges = c.frames_raw(), c.edges_raw()
    text = write_calibration(edges, frames, args.format, _progress(args, len(edges), "dumping"))
    if args.output:
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)
    return 0
