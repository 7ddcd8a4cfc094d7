"""A minimal websocket client of a viser server, speaking its wire protocol as a browser does.

A browser's page connects with the subprotocol `viser-v<version>`; the server then replays its
scene (every message that builds the current state) and marks the end of that replay with a
`ReplayDoneMessage`. Each websocket frame is

    [8 bytes] length of the msgpack payload (little-endian), [8 bytes] length of its zstd form,
    [zstd(msgpack)] {"messages": [...], "binaryBufferLengths": [...]}, then the binary buffers,
    each starting on an 8-byte boundary of the frame.

Arrays inside messages are placeholders {"__binary_index": i, "dtype": ...} pointing into those
buffers; `scene` puts the arrays back. What a browser sends back is one plain msgpack message
per frame (`interact`): the viewer's camera first (the server counts a client as connected
from then on), then clicks and GUI updates.
"""

from __future__ import annotations

import asyncio

import msgspec
import numpy as onp
import viser
import websockets
import zstandard


def _decode_frame(frame: bytes) -> list[dict]:
    inner_len = int.from_bytes(frame[:8], "little")
    zlen = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + zlen], inner_len)
    payload = msgspec.msgpack.decode(inner)
    buffers, offset = [], 16 + zlen
    for n in payload["binaryBufferLengths"]:
        offset += (8 - offset % 8) % 8
        buffers.append(frame[offset : offset + n])
        offset += n

    def restore(x):
        if isinstance(x, dict):
            if "__binary_index" in x and "dtype" in x:
                return onp.frombuffer(buffers[x["__binary_index"]], dtype=x["dtype"])
            return {k: restore(v) for k, v in x.items()}
        if isinstance(x, list):
            return [restore(v) for v in x]
        return x

    return [restore(m) for m in payload["messages"]]


def camera_message(position=(0.0, 0.0, -3.0)) -> dict:
    """The `ViewerCameraMessage` a browser sends on connecting (looking down +z)."""
    return {
        "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": position,
        "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640,
        "look_at": (0.0, 0.0, 0.0), "up_direction": (0.0, -1.0, 0.0),
    }  # fmt: skip


async def _session(port: int, steps, timeout: float) -> list[list[dict]]:
    """Replay the scene, then for each (outgoing messages, until) of `steps` send them and
    receive until `until(received so far in this step)`; the messages of each stage."""
    protocol = websockets.Subprotocol(f"viser-v{viser.__version__}")
    stages: list[list[dict]] = [[]]
    async with websockets.connect(
        f"ws://127.0.0.1:{port}", subprotocols=[protocol], max_size=None
    ) as ws:
        while not any(m["type"] == "ReplayDoneMessage" for m in stages[0]):
            stages[0] += _decode_frame(await asyncio.wait_for(ws.recv(), timeout))
        for outgoing, until in steps:
            for m in outgoing:
                await ws.send(msgspec.msgpack.encode(m))
            stages.append([])
            while not until(stages[-1]):
                stages[-1] += _decode_frame(await asyncio.wait_for(ws.recv(), timeout))
    return stages


def interact(port: int, steps, timeout: float = 60.0) -> list[list[dict]]:
    """Connect as a browser and play `steps`, [(messages to send, until(received) -> bool)];
    returns [the replay, what each step received]."""
    return asyncio.run(_session(port, steps, timeout))


def scene(port: int, timeout: float = 30.0) -> dict[str, dict]:
    """The scene nodes a browser connecting to `port` now receives: name -> message (the last
    one of that name, with "position" set from the last `SetPositionMessage`; a node removed in
    the replay is left out)."""
    nodes: dict[str, dict] = {}
    for m in interact(port, [], timeout)[0]:
        if m["type"] == "RemoveSceneNodeMessage":
            nodes.pop(m["name"], None)
        elif m["type"] == "SetPositionMessage" and m["name"] in nodes:
            nodes[m["name"]]["position"] = m["position"]
        elif "name" in m and "props" in m:
            nodes[m["name"]] = m
    return nodes


def splat_count(node: dict) -> int:
    """Gaussians in a `GaussianSplatsMessage` (8 uint32 words each)."""
    return len(node["props"]["buffer"]) // 8


def segments(node: dict) -> onp.ndarray:
    """The (M, 2, 3) points of a `LineSegmentsMessage`."""
    return onp.asarray(node["props"]["points"], onp.float32).reshape(-1, 2, 3)
