"""A Foxglove WebSocket client on its own thread: connect, subscribe by topic, hand on messages, reconnect.

One asyncio loop on a daemon thread owns the socket (`websockets`). The session's thread never waits on it:
messages go to `on_message` as they arrive (the live stream's `put`, and the recorder), and what the session asks
(`subscribe_topics`, `publish`) is posted to the loop. Subscriptions are by topic, so they survive a reconnect:
whenever the server advertises a wanted topic (at connect, or later when its publisher appears) it is subscribed.

When the connection drops or cannot be made, the client waits and tries again, doubling the wait from
`backoff_s[0]` to `backoff_s[1]` (reset once a connection has lasted RESET_AFTER_S); `status` says what it is
doing, for the page. Frames that break the protocol are counted in `bad_frames` with the first reasons in
`problems`, and the connection goes on.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from typing import Any

from prism_loc.live import protocol as wire
from prism_loc.live.stream import RawMessage

BACKOFF_S = (0.5, 8.0)  # first and longest wait before reconnecting
RESET_AFTER_S = 5.0  # a connection that lasted this long starts the backoff again from the first wait
MAX_FRAME_BYTES = 64 * 2**20  # the largest frame accepted (a dense 3D LiDAR cloud is a few MB)
OPEN_TIMEOUT_S = 5.0
MAX_PROBLEMS = 20  # reasons kept


class FoxgloveClient:
    """Connects to `url` (ws:// or wss://, from the command line only) and keeps connecting until `close()`."""

    def __init__(
        self,
        url: str,
        on_message: Callable[[RawMessage], None],
        backoff_s: tuple[float, float] = BACKOFF_S,
        max_frame_bytes: int = MAX_FRAME_BYTES,
    ) -> None:
        self.url = url
        self.on_message = on_message
        self.backoff_s = backoff_s
        self.max_frame_bytes = max_frame_bytes
        self.status = "connecting"
        self.connections = 0  # connections made so far (a reconnect makes it 2, ...)
        self.capabilities: frozenset[str] = frozenset()
        self.server_name = ""
        self.bad_frames = 0
        self.problems: list[str] = []
        self._wanted: set[str] = set()
        self._channels: dict[int, wire.ChannelInfo] = {}  # this connection's advertised channels
        self._subscriptions: dict[int, wire.ChannelInfo] = {}  # subscription id -> channel
        self._subscribed_topics: set[str] = set()
        self._client_channels: dict[str, int] = {}  # topic -> our advertised channel id, this connection
        self._next_id = 1
        self._ws: Any = None
        self._advertised = threading.Event()  # set once the first advertise of a connection is in
        self._loop = asyncio.new_event_loop()
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._thread_main, name="prism-loc-live", daemon=True)

    # --- any thread ---------------------------------------------------------------------------------
    def start(self) -> FoxgloveClient:
        self._thread.start()
        return self

    def close(self, timeout: float = 5.0) -> None:
        if self._thread.is_alive() and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(timeout)
        self.status = "closed"

    def wait_advertised(self, timeout: float) -> bool:
        """True once a connection is up and the server's first advertise has arrived (within `timeout` s)."""
        return self._advertised.wait(timeout)

    @property
    def connected(self) -> bool:
        return self._ws is not None

    def channels(self) -> list[wire.ChannelInfo]:
        return list(self._channels.values())

    def subscribe_topics(self, topics: set[str] | list[str]) -> None:
        """Subscribe to these topics now and on every later (re)connection, whenever the server advertises them."""
        self._wanted |= set(topics)
        self._post(self._subscribe_wanted())

    def publish(self, topic: str, schema_name: str, schema: str, payload: bytes, timeout: float = 2.0) -> bool:
        """Send one CDR message on `topic` (advertised as a client channel first); False when the server does not
        offer clientPublish or there is no connection now."""
        future = self._post(self._publish(topic, schema_name, schema, payload))
        try:
            return bool(future.result(timeout)) if future is not None else False
        except Exception:  # a connection dropping under the send: not sent
            return False

    # --- the loop's thread --------------------------------------------------------------------------
    def _post(self, coroutine: Any) -> Any:
        if not self._thread.is_alive():
            coroutine.close()
            return None
        return asyncio.run_coroutine_threadsafe(coroutine, self._loop)

    def _thread_main(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._run())
        self._loop.close()

    async def _run(self) -> None:
        import websockets

        self._stop = asyncio.Event()
        delay = self.backoff_s[0]
        while not self._stop.is_set():
            started = time.monotonic()
            reason = "the server closed the connection"
            try:
                async with websockets.connect(
                    self.url,
                    subprotocols=list(wire.SUBPROTOCOLS),
                    max_size=self.max_frame_bytes,
                    open_timeout=OPEN_TIMEOUT_S,
                    compression=None,
                ) as ws:
                    self._ws, self.status = ws, "connected"
                    self.connections += 1
                    reader = asyncio.ensure_future(self._read(ws))
                    stopper = asyncio.ensure_future(self._stop.wait())
                    await asyncio.wait({reader, stopper}, return_when=asyncio.FIRST_COMPLETED)
                    stopper.cancel()
                    if reader.done() and reader.exception() is not None:
                        raise reader.exception()
                    reader.cancel()
            except (TimeoutError, OSError, websockets.WebSocketException) as exc:
                reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            finally:
                self._forget_connection()
            if self._stop.is_set():
                break
            if time.monotonic() - started >= RESET_AFTER_S:
                delay = self.backoff_s[0]
            self.status = f"reconnecting in {delay:.1f} s ({reason})"
            try:
                await asyncio.wait_for(self._stop.wait(), delay)
            except TimeoutError:
                pass
            delay = min(delay * 2, self.backoff_s[1])
            self.status = "connecting"

    def _forget_connection(self) -> None:
        self._ws = None
        self._advertised.clear()
        self._channels.clear()
        self._subscriptions.clear()
        self._subscribed_topics.clear()
        self._client_channels.clear()

    async def _read(self, ws: Any) -> None:
        async for frame in ws:
            try:
                if isinstance(frame, str):
                    await self._on_text(frame)
                else:
                    self._on_binary(frame)
            except wire.ProtocolError as exc:
                self._problem(str(exc))

    async def _on_text(self, text: str) -> None:
        op, obj = wire.parse_text(text)
        if op == "serverInfo":
            self.capabilities = wire.server_capabilities(obj)
            self.server_name = str(obj.get("name", ""))[:200]
        elif op == "advertise":
            channels, problems = wire.parse_channels(obj)
            for problem in problems:
                self._problem(problem)
            self._channels.update({c.id: c for c in channels})
            self._advertised.set()
            await self._subscribe_wanted()
        elif op == "unadvertise":
            for cid in wire.unadvertised_ids(obj):
                gone = self._channels.pop(cid, None)
                for sid in [s for s, c in self._subscriptions.items() if c.id == cid]:
                    del self._subscriptions[sid]
                if gone is not None:
                    self._subscribed_topics.discard(gone.topic)
        elif op == "status" and obj.get("level", 0) >= 1:
            self._problem(f"server status: {str(obj.get('message', ''))[:300]}")

    def _on_binary(self, frame: bytes) -> None:
        kind, subscription, log_ns, payload = wire.parse_binary(frame)
        if kind != "message":
            return
        channel = self._subscriptions.get(subscription)
        if channel is not None:  # else: an unsubscribed channel's last message, still in flight
            self.on_message(RawMessage(channel, log_ns, bytes(payload)))

    async def _subscribe_wanted(self) -> None:
        ws = self._ws
        if ws is None:
            return
        pairs = []
        for channel in self._channels.values():
            if channel.topic in self._wanted and channel.topic not in self._subscribed_topics:
                sid = self._new_id()
                self._subscriptions[sid] = channel
                self._subscribed_topics.add(channel.topic)  # the first channel of a topic; a second is left alone
                pairs.append((sid, channel.id))
        if pairs:
            await ws.send(wire.subscribe(pairs))

    async def _publish(self, topic: str, schema_name: str, schema: str, payload: bytes) -> bool:
        ws = self._ws
        if ws is None or wire.CLIENT_PUBLISH not in self.capabilities:
            return False
        cid = self._client_channels.get(topic)
        if cid is None:
            cid = self._client_channels[topic] = self._new_id()
            await ws.send(wire.client_advertise(cid, topic, schema_name, schema))
        await ws.send(wire.client_message(cid, payload))
        return True

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def _problem(self, text: str) -> None:
        self.bad_frames += 1
        if len(self.problems) < MAX_PROBLEMS:
            self.problems.append(text)
