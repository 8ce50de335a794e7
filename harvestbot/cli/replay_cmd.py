"""``harvestbot replay RUN.mcap``: today's perception on a recording's frames (with the sunlight
and intrinsics recorded with each), compared with the detections recorded then: matched, new,
lost and moved (> 5 mm), as a table, ``--json`` and ``--sheet`` (a contact sheet of the frames
that changed). This is how a perception change is checked against real days in the tunnel
(docs/recording.md).

``--console`` instead plays the recording into the operator console (play / pause, a time
slider, the speed): the 3D view, camera, devices, log and attempt records at the slider's time.
Nothing can be commanded from it.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
from typing import Any

from harvestbot.cli._common import (
    add_config_option,
    add_json_option,
    config_from_args,
    output_path,
    print_json,
)
from harvestbot.core.errors import ConfigurationError


def register(sub: Any) -> None:
    """Add the ``replay`` command."""
    p = sub.add_parser("replay", help="today's perception on a recording's frames, compared")
    p.add_argument("recording", metavar="RUN.mcap")
    p.add_argument(
        "--segmentation",
        choices=("paper", "improved"),
        default=None,
        help="segmentation to replay with (default: the one each frame was recorded with)",
    )
    p.add_argument("--sheet", metavar="OUT.png", help="contact sheet of the changed frames")
    p.add_argument(
        "--console",
        action="store_true",
        help="play the recording into the operator console (play/pause, a time slider)",
    )
    p.add_argument("--host", default=None, help="--console: address (default from config)")
    p.add_argument("--port", type=int, default=None, help="--console: port (default from config)")
    p.add_argument("--speed", type=float, default=1.0, help="--console: replay speed (default 1)")
    p.add_argument("--play", action="store_true", help="--console: start playing at once")
    p.add_argument(
        "--duration", type=float, default=None, help="--console: serve this many seconds, then stop"
    )
    add_config_option(p)
    add_json_option(p)
    p.set_defaults(handler=_replay)


def _replay(args: argparse.Namespace) -> int:
    if args.console:
        return _console(args)
    from harvestbot.recording.reader import read_recording
    from harvestbot.recording.replay import compare, totals
    from harvestbot.vision.pipeline import Perception

    config = config_from_args(args)
    recording = read_recording(args.recording)
    pipelines: dict[tuple[str, str], Perception] = {}
    changes, pairs = [], []
    for rf in recording.frames:
        mode = args.segmentation or rf.perception.get("segmentation") or config.vision.segmentation
        threshold = rf.perception.get("threshold_mode") or config.vision.threshold_mode
        key = (mode, threshold)
        if key not in pipelines:
            pipelines[key] = Perception(
                config.vision,
                config.camera,
                config.planning,
                segmentation=mode,
                threshold_mode=threshold,
            )
        result = pipelines[key].process(rf.frame, rf.perception.get("sunlight"))
        change = compare(rf, result.detections)
        changes.append(change)
        if change.changed:
            pairs.append((rf, change))
    t = totals(changes)
    out: dict[str, Any] = {
        "recording": args.recording,
        "segmentation": args.segmentation or "as recorded",
        **t,
        "unpaired_frames": recording.unpaired,
        "truncated": recording.truncated,
        "changed": [c.as_dict() for _, c in pairs],
    }
    if args.sheet:
        import cv2

        from harvestbot.recording.sheet import contact_sheet

        path = output_path(args.sheet, "contact sheet")
        title = f"replay of {args.recording} ({out['segmentation']}): {len(pairs)} changed frames"
        cv2.imwrite(str(path), contact_sheet(pairs, title))
        out["sheet"] = str(path)
    if args.json:
        print_json(out)
    else:
        print(_table(out, changes))
    return 0


def _table(out: dict[str, Any], changes: list[Any]) -> str:
    lines = [
        f"{out['recording']}: {out['frames']} perceived frames replayed "
        f"(segmentation {out['segmentation']})"
        + (", file cut short (read to its last complete chunk)" if out["truncated"] else "")
    ]
    changed = [c for c in changes if c.changed]
    if changed:
        lines.append(" frame    time s  area  recorded  today  matched  moved  lost  new")
        for c in changed:
            lines.append(
                f"{c.frame_id:>6}{c.time_s:>10.1f}{c.area_id if c.area_id is not None else '-':>6}"
                f"{len(c.recorded):>10}{len(c.today):>7}{c.matched:>9}{len(c.moved):>7}"
                f"{len(c.lost):>6}{len(c.new):>5}"
            )
    lines.append(
        f"total: {out['recorded_detections']} recorded, {out['today_detections']} today; "
        f"matched {out['matched']}, moved {out['moved']}, lost {out['lost']}, new {out['new']} "
        f"in {out['changed_frames']} changed frame(s)"
    )
    if out["unpaired_frames"]:
        lines.append(f"{out['unpaired_frames']} frame(s) skipped: their images were not recorded")
    if "sheet" in out:
        lines.append(f"wrote the contact sheet to {out['sheet']}")
    return "\n".join(lines)


def _console(args: argparse.Namespace) -> int:
    """Serve the recording in the operator console until Ctrl-C / SIGTERM (or ``--duration``)."""
    from harvestbot.recording.player import Player
    from harvestbot.recording.replay_link import ReplayLink
    from harvestbot.recording.timeline import load_timeline
    from web.console import Console
    from web.replay_panel import ReplayPanel

    config = config_from_args(args)
    cfg = config.console.model_copy(
        update={k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    )
    timeline = load_timeline(args.recording)
    try:
        player = Player(timeline.start_s, timeline.end_s, speed=args.speed)
    except ValueError as e:
        raise ConfigurationError(str(e), key="--speed") from None
    link = ReplayLink(timeline, player)
    console = Console(
        link, cfg, token=None, label="harvestbot replay", commands=False,
        panels=[lambda server: ReplayPanel(server, timeline, player)],
    )  # fmt: skip
    done = threading.Event()
    with contextlib.suppress(ValueError):  # not the main thread (tests): Ctrl-C only
        signal.signal(signal.SIGTERM, lambda *_: done.set())
    console.start()
    try:
        span = timeline.end_s - timeline.start_s
        print(
            f"replaying {args.recording} ({span:.0f} s of robot time, {len(timeline.perception)} "
            f"perceived frames) at {console.url} (a recording: nothing can be commanded; "
            "Ctrl-C stops)",
            flush=True,
        )
        if args.play:
            player.play()
        with contextlib.suppress(KeyboardInterrupt):
            done.wait(args.duration)
    finally:
        console.stop()
    return 0
