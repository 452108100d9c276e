"""The listener methods of :class:`~framegraph.graph.FrameGraph` (a mixin): who is told
about applied writes, and how.

Two kinds of listener: ``subscribe(listener)`` calls ``listener(version)`` after every
applied write; ``subscribe_changes(listener)`` calls ``listener(version, changes)`` with
the write's change records (live, replayed or replicated), in apply order. Both return
an unsubscribe function.

Notes
-----
Listeners are called by :meth:`ListenerMethods._notify`, which the facade and
:mod:`framegraph._apply` call once per applied write, after the state lock is released
(so a listener may read the graph), and a listener's exception is swallowed: a listener
never breaks a write. The two lists, ``_listeners`` and ``_change_listeners``, are the
facade's state (made in its constructor); its fast paths read them to skip building
change records nobody listens to.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

__all__ = ["ListenerMethods"]


class ListenerMethods:
    """``subscribe``, ``subscribe_changes`` and the ``_notify`` that calls them."""

    _listeners: list[Callable[[int], None]]  # (made by FrameGraph.__init__)
    _change_listeners: list[Callable[[int, list], None]]

    def subscribe(self, listener: Callable[[int], None]) -> Callable[[], None]:
        """Call ``listener(version)`` after every applied write; returns an unsubscribe."""
        return _subscribe(self._listeners, listener)

    def subscribe_changes(self, listener: Callable[[int, list], None]) -> Callable[[], None]:
        """Call ``listener(version, changes)`` with the change records of every applied
        write (live, replayed or replicated), in apply order, outside the locks; returns
        an unsubscribe."""
        return _subscribe(self._change_listeners, listener)

    def _notify(self, version: int, changes) -> None:
        """Tell listeners about the new version (outside the locks, so they may read)."""
        for listener in list(self._listeners):
            with contextlib.suppress(Exception):  # a listener must never break a write
                listener(version)
        if changes is not None:
            for change_listener in list(self._change_listeners):
                with contextlib.suppress(Exception):
                    change_listener(version, changes)


def _subscribe(listeners: list, listener) -> Callable[[], None]:
    listeners.append(listener)

    def unsubscribe() -> None:
        with contextlib.suppress(ValueError):
            listeners.remove(listener)

    return unsubscribe
