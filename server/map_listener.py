"""LISTEN autolabel_map: drop an API process's cached map bodies of a scene when the database
says the scene's map changed (the triggers of migration 0003 NOTIFY its id at commit).

One asyncio task per API process (started by the app's lifespan) on its own autocommit
connection. While it is connected the cache is `live` (hits need no query); when the connection
fails (or a ping does not come back) the cache goes not-live at once, which empties it and makes
every hit validate with one query, and the task reconnects with backoff; once it LISTENs again
it empties the cache again and goes live. Notifications are delivered in commit order, between
the listener's own statements, and never lost while the connection lives.

What this does not give: a write committed by ANOTHER process is seen by this process's next
GET only once its notification has arrived (PostgreSQL sends it at commit; bench/service.py
measures commit -> changed body). The API's own review route drops its process's entries
itself, so a client reads back its own review from the instance it wrote through.
"""

from __future__ import annotations

import asyncio
import logging

import psycopg

from server.geojson_cache import GeojsonCache

log = logging.getLogger(__name__)

CHANNEL = "autolabel_map"  # the channel migration 0003's triggers notify
APPLICATION_NAME = "autolabel-map-listener"


class MapChangeListener:
    """Keeps `cache` in step with the database at `url` (a libpq URL)."""

    def __init__(
        self,
        url: str,
        cache: GeojsonCache,
        *,
        ping_s: float = 5.0,
        retry_s: tuple[float, float] = (0.1, 5.0),
    ) -> None:
        if ping_s <= 0:
            raise ValueError(f"ping_s must be > 0, got {ping_s}")
        self.url = url
        self.cache = cache
        self.ping_s = ping_s
        self.retry_s = retry_s
        self.connects = 0  # successful LISTENs (1 + reconnections)
        self.notifications = 0
        self._listening = asyncio.Event()
        self._stopping = False
        self._task: asyncio.Task[None] | None = None

    def start(self) -> asyncio.Task[None]:
        """Run the listener as a task of the running loop (`run`); `stop` ends it."""
        if self._task is not None:
            raise RuntimeError("the map change listener is already started")
        self._task = asyncio.create_task(self.run(), name="map-change-listener")
        return self._task

    async def stop(self, *, timeout_s: float = 5.0) -> bool:
        """End the task `start` made: flag the stop, then cancel until it has ended (a
        cancellation can be lost in a race on Python 3.11: asyncio.wait_for swallows it when
        the awaited call finishes at the same moment; the flag ends the loop then). False if
        it had not ended within `timeout_s`; True at once when it was never started."""
        self._stopping = True
        task = self._task
        if task is None:
            return True
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not task.done() and loop.time() < deadline:
            task.cancel()
            await asyncio.wait({task}, timeout=min(0.5, max(deadline - loop.time(), 0.0)))
        if not task.done():
            log.warning("map change listener did not stop within %.0f s", timeout_s)
            return False
        return True

    async def wait_listening(self, timeout_s: float) -> bool:
        """Wait until the first LISTEN is in place; False if it was not within `timeout_s`."""
        try:
            async with asyncio.timeout(timeout_s):
                await self._listening.wait()
        except TimeoutError:
            return False
        return True

    async def run(self) -> None:
        """Listen until cancelled or stopped, reconnecting after any failure."""
        wait_s = self.retry_s[0]
        while not self._stopping:
            connects = self.connects
            try:
                await self._listen_once()
            except asyncio.CancelledError:
                raise
            except (psycopg.Error, OSError, TimeoutError) as exc:
                log.warning(
                    "map change listener lost its connection (%s); retrying in %.1f s", exc, wait_s
                )
            finally:
                self._listening.clear()
                self.cache.set_live(False)
            if self.connects > connects:  # it had been up: retry soon
                wait_s = self.retry_s[0]
            await asyncio.sleep(wait_s)
            wait_s = min(wait_s * 2, self.retry_s[1])

    async def _listen_once(self) -> None:
        conn = await psycopg.AsyncConnection.connect(
            self.url, autocommit=True, application_name=APPLICATION_NAME, connect_timeout=10
        )
        async with conn:
            await conn.execute(f"LISTEN {CHANNEL}")
            self.connects += 1
            # From here on every change is announced; drop what may have changed before.
            self.cache.set_live(True)
            self._listening.set()
            while not self._stopping:
                async for note in conn.notifies(timeout=self.ping_s):
                    self._apply(note.payload)
                # A dead peer that never closed the socket shows here (no answer in ping_s).
                async with asyncio.timeout(self.ping_s):
                    await conn.execute("SELECT 1")

    def _apply(self, payload: str) -> None:
        if payload.isdigit():
            self.cache.invalidate_scene(int(payload))
        else:  # '*' (TRUNCATE) or anything unexpected: drop everything
            self.cache.invalidate_all()
        self.notifications += 1  # after: whoever sees the count sees the cache without it
