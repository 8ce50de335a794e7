"""``harvestbot bench console --attack``: what unauthenticated clients can cost the console.

Issue 18's measure, on the fake link with an operator token (so every client is a viewer):
40 form messages of 1 MiB with distinct ids (each from a fresh bare websocket: the console
closes a connection that sends one), then 300 quick connect/close cycles (every second one
sends a camera message, so viser registers it and the console builds its widgets). Before and
after: the process's resident memory, the per-client state kept (console, gate, guard, edge and
viser's own tables), and the bytes a new viewer downloads first. Target: memory back within
5 MiB, no client state left, the first download unchanged.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import threading
import time
from typing import Any

#: Issue 18's attack: 40 messages of 1 MiB, 300 connect/close cycles; memory target (MiB).
FORMS, FORM_BYTES, CYCLES = 40, 1 << 20, 300
MEMORY_TARGET_MIB = 5.0
#: How long the console gets to tear the clients down (s).
SETTLE_S = 10.0
TOKEN = "bench-attack-token-4f9c2e81d07a"


def rss_mib(*, trim: bool = False) -> float:
    """This process's resident memory (MiB), from /proc; with ``trim``, after glibc's
    ``malloc_trim`` has handed free heap pages back (what is still in use, not cached)."""
    if trim:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / (1 << 20)


def client_state(console: Any) -> dict[str, int]:
    """Entries kept per client by the console, its gate and guard, the edge and viser."""
    server = console.server
    ws = server._websock_server
    gate, guard = console.gate, console.guard
    return {
        "console_clients": len(console._clients),
        "gate": len(gate._operators) + len(gate._client_failures) + len(gate._client_next_ok_s),
        "guard_widgets": len(guard._owner),
        "edge_peers": len(console.edge.peers()) if hasattr(console, "edge") else 0,
        "viser_clients": len(server.get_clients()),
        "viser_connections": len(ws._client_state_from_id),
    }


def first_download(port: int) -> int:
    """Bytes a new viewer receives up to viser's end-of-replay marker (the replayed scene)."""
    from harvestbot.cli.bench_console import open_viser_ws, send_camera

    ws = open_viser_ws(port)
    total = 0
    try:
        send_camera(ws)
        deadline = time.monotonic() + SETTLE_S
        while time.monotonic() < deadline:
            window = ws.recv(timeout=SETTLE_S)
            total += len(window)
            if REPLAY_DONE in _messages_of(window):
                return total
        raise RuntimeError("no end-of-replay marker within the settle time")
    finally:
        ws.close()


#: viser's end-of-replay marker, as its type name appears in a window's msgpack.
REPLAY_DONE = b"ReplayDoneMessage"


def _messages_of(window: bytes) -> bytes:
    """The msgpack part of one viser window: [8 B size][8 B compressed size][zstd]..."""
    import zstandard

    size = int.from_bytes(window[:8], "little")
    compressed = int.from_bytes(window[8:16], "little")
    return zstandard.ZstdDecompressor().decompress(window[16 : 16 + compressed], size)


def _forms(port: int) -> int:
    """Send the 1 MiB form messages; how many the console accepted without closing."""
    import msgspec.msgpack
    from viser import _messages as vm
    from websockets.exceptions import ConnectionClosed

    from harvestbot.cli.bench_console import open_viser_ws

    accepted = 0
    for i in range(FORMS):
        ws = open_viser_ws(port)
        try:
            msg = vm.GuiFormDirtyMessage(uuid=f"{i:04d}" + "x" * FORM_BYTES)
            ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))
            deadline = time.monotonic() + 0.3
            while time.monotonic() < deadline:
                with contextlib.suppress(TimeoutError):
                    ws.recv(timeout=0.05)
            accepted += 1  # still open: the console took the message
        except ConnectionClosed:
            pass  # closed by the console: refused
        finally:
            ws.close()
    return accepted


def _cycles(port: int) -> int:
    from harvestbot.cli.bench_console import open_viser_ws, send_camera

    refused = 0
    for i in range(CYCLES):
        try:
            ws = open_viser_ws(port)
        except Exception:
            refused += 1
            continue
        if i % 2:
            send_camera(ws)
        ws.close()
    return refused


def _settled(console: Any) -> dict[str, int]:
    deadline = time.monotonic() + SETTLE_S
    state = client_state(console)
    while time.monotonic() < deadline and any(state.values()):
        time.sleep(0.1)
        state = client_state(console)
    return state


def _one_attack(console: Any) -> dict[str, Any]:
    """One round: the form messages, then the cycles; memory, state and download around it."""
    port = console.port
    _settled(console)
    gc.collect()
    before_mib, before_dl = rss_mib(), first_download(port)
    before_trim = rss_mib(trim=True)
    threads_before = threading.active_count()
    t0 = time.perf_counter()
    accepted = _forms(port)
    refused_cycles = _cycles(port)
    attack_s = time.perf_counter() - t0
    state = _settled(console)
    gc.collect()
    time.sleep(1.0)
    after_mib, after_dl = rss_mib(), first_download(port)
    after_trim = rss_mib(trim=True)
    return {
        "forms_kept_open": accepted,
        "cycles_refused": refused_cycles,
        "attack_s": round(attack_s, 1),
        "rss_before_mib": round(before_mib, 1),
        "rss_after_mib": round(after_mib, 1),
        "rss_growth_mib": round(after_mib - before_mib, 1),
        "rss_trimmed_before_mib": round(before_trim, 1),
        "rss_trimmed_after_mib": round(after_trim, 1),
        "rss_trimmed_growth_mib": round(after_trim - before_trim, 1),
        "threads_before": threads_before,
        "threads_after": threading.active_count(),
        "client_state_after": state,
        "first_download_before_bytes": before_dl,
        "first_download_after_bytes": after_dl,
        "state_ok": not any(state.values()),
        "download_ok": abs(after_dl - before_dl) <= max(1024, before_dl // 100),
    }


def measure_attack(console: Any, rounds: int = 2) -> dict[str, Any]:
    """The attack ``rounds`` times against a started console. Round 1 starts from a console
    that has served 3 viewers; it includes one-time growth (viser's 32 pool threads and their
    malloc arenas start on first use). Later rounds show whether anything accumulates."""
    for _ in range(3):
        first_download(console.port)
    results = [_one_attack(console) for _ in range(rounds)]
    edge = getattr(console.stats(), "edge", None)
    first, last = results[0], results[-1]
    return {
        "forms_per_round": FORMS,
        "form_bytes": FORM_BYTES,
        "cycles_per_round": CYCLES,
        "rounds": results,
        "rss_growth_total_mib": round(last["rss_after_mib"] - first["rss_before_mib"], 1),
        "refused_handshakes": getattr(edge, "refused_handshakes", None),
        "oversized_closed": getattr(edge, "oversized", None),
        "malformed_closed": getattr(edge, "malformed", None),
        "dropped_kinds": dict(getattr(edge, "dropped_kinds", {})),
        # Judged on memory in use (after malloc_trim): glibc keeps freed heap pages mapped.
        "memory_ok": all(r["rss_trimmed_growth_mib"] <= MEMORY_TARGET_MIB for r in results),
        "state_ok": all(r["state_ok"] for r in results),
        "download_ok": all(r["download_ok"] for r in results),
    }


def run_attack() -> dict[str, Any]:
    """The attack on a console with a token over the fake link, as ``console --fake`` serves."""
    from harvestbot.config.models import ConsoleConfig
    from web.console import Console
    from web.fake_link import FakeRobotLink

    link = FakeRobotLink()
    link.start()
    console = Console(link, ConsoleConfig(host="127.0.0.1", port=0), token=TOKEN)
    console.start()
    try:
        return measure_attack(console)
    finally:
        console.stop()
        link.stop()


def report_attack(r: dict[str, Any]) -> str:
    """The attack's figures for a person."""
    ok = {True: "OK", False: "MISSED"}
    lines = [
        f"attack per round: {r['forms_per_round']} x {r['form_bytes'] >> 20} MiB form messages "
        f"from bare websockets, then {r['cycles_per_round']} connect/close cycles",
    ]
    for i, x in enumerate(r["rounds"], 1):
        lines += [
            f"round {i}: {x['forms_kept_open']} form messages not refused, "
            f"{x['cycles_refused']} cycles refused, {x['attack_s']} s; memory "
            f"{x['rss_before_mib']} -> {x['rss_after_mib']} MiB ({x['rss_growth_mib']:+.1f}; "
            f"threads {x['threads_before']} -> {x['threads_after']}); after malloc_trim "
            f"{x['rss_trimmed_before_mib']} -> {x['rss_trimmed_after_mib']} MiB "
            f"({x['rss_trimmed_growth_mib']:+.1f})",
            f"  client state left: {x['client_state_after']} ({ok[x['state_ok']]}); first "
            f"download {x['first_download_before_bytes']} -> {x['first_download_after_bytes']} "
            f"bytes ({ok[x['download_ok']]})",
        ]
    lines.append(
        f"memory in use back within {MEMORY_TARGET_MIB:g} MiB each round (after malloc_trim): "
        f"{ok[r['memory_ok']]} (raw RSS over all rounds {r['rss_growth_total_mib']:+.1f} MiB); "
        f"closed for size: {r['oversized_closed']}; malformed: {r['malformed_closed']}; "
        f"refused handshakes: {r['refused_handshakes']}; dropped kinds: {r['dropped_kinds']}"
    )
    return "\n".join(lines)
