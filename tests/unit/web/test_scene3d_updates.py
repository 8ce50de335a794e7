"""The 3D view sends the row once and then only what changed (issue 19: plants kept on screen)."""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import Any

import numpy as np
from viser import _messages as vm

from web.scene3d import MM


class Sent:
    """What the console queues to viser from now on: created node names and updated props."""

    def __init__(self, console: Any) -> None:
        self.created: Counter[str] = Counter()
        self.updated: Counter[tuple[str, str]] = Counter()
        ws = console.server.scene._websock_interface
        queue = ws.queue_message

        def counting(message: Any) -> None:
            if isinstance(message, vm._CreateSceneNodeMessage):
                self.created[message.name] += 1
            elif isinstance(message, vm.SceneNodeUpdateMessage):
                for prop in message.updates:
                    self.updated[(message.name, prop)] += 1
            elif isinstance(message, vm.SetPositionMessage):
                self.updated[(message.name, "position")] += 1
            queue(message)

        ws.queue_message = counting


def _next(view, **changes):
    return dataclasses.replace(view, version=view.version + 1, **changes)


def test_a_moved_and_picked_berry_updates_arrays_without_recreating_nodes(make_console, link):
    console = make_console(token=None)
    scene3d, view = console._scene3d, link.scene()
    assert not scene3d.draw_scene(view)  # drawn at start; nothing new
    sent = Sent(console)
    b0 = view.berries[0]
    moved = dataclasses.replace(b0, position_mm=(b0.position_mm[0] + 5.0, *b0.position_mm[1:]))
    picked = dataclasses.replace(view.berries[1], state="picked")
    view2 = _next(view, berries=(moved, picked, *view.berries[2:]))
    assert scene3d.draw_scene(view2)
    assert not sent.created, sent.created
    assert sent.updated[("/row/berries/body", "batched_positions")] == 1
    assert sent.updated[("/row/berries/body", "batched_opacities")] == 1
    assert sent.updated[("/row/berries/state", "batched_colors")] == 1
    assert sent.updated[("/row/berries/peduncles", "points")] == 1
    handle = console.server.scene._handle_from_node_name["/row/berries/body"]
    assert np.allclose(handle.batched_positions[0], np.array(moved.position_mm) * MM, atol=1e-6)


def test_driving_along_the_row_moves_one_frame(make_console, link):
    console = make_console(token=None)
    scene3d, view = console._scene3d, link.scene()
    sent = Sent(console)
    assert scene3d.draw_scene(_next(view, base_offset_mm=1500.0))
    assert not sent.created
    assert set(sent.updated) == {("/row", "position")}
    row = console.server.scene._handle_from_node_name["/row"]
    assert np.allclose(row.position, (-1.5, 0.0, 0.0))
    # The whole-row view frames the row where it now is (arm frame: row x - offset).
    (cx, *_), _look = scene3d.whole_row_camera()
    assert np.isclose(cx, (600.0 - 1500.0) * MM)


def test_plants_are_sent_again_only_when_the_row_changes(make_console, link):
    console = make_console(token=None)
    scene3d, view = console._scene3d, link.scene()
    sent = Sent(console)
    same = _next(view, plants=tuple(view.plants))
    assert not scene3d.draw_scene(same)  # equal plants, a new version: nothing to send
    assert not sent.created
    scene3d.draw_scene(_next(same, plants=view.plants[:3], berries=view.berries[:5]))
    assert sent.created["/row/crowns"] == 1 and sent.created["/row/leaves"] == 1
    assert sent.created["/row/berries/body"] == 1  # a different set of berries: sent anew
