"""Simulated participants: ``throwlab bots`` drives the HTTP API the way people would.

Each bot joins the study, consents, reads the instructions, and rates every throw of both
conditions with the simulated rater of the study configuration for that condition
(:mod:`study.raters`, judging the landing point the participant state reports against the
target), with a think time between seeing a throw and rating it; then it takes the break, answers
the questionnaire and checks it got a completion code. Like a browser it fetches each throw's
recording and reports it shown before rating.

The latency measured is that of the rating POST: from sending the rating to holding the next
state with the next throw ready (the server simulates and records the next throw before it
answers). Bots run concurrently on one asyncio loop (httpx), but enrol one after another in
index order: the study numbers its participants in the order they join, and the number chooses
the condition order and, with a base seed (``[power] seed``), the learner's seeds, so on a seeded
study the same ``throwlab bots --seed`` gives every bot the same runs each time.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import httpx
import numpy as np


class LabelRater(Protocol):
    """A simulated person: a throw's errors (m) to a label (what :class:`study.raters.Rater`
    offers for the conditions people rate in)."""

    def rate(self, signed_error: float, lateral_error: float) -> str: ...


RaterFactory = Callable[[str, int], LabelRater]
"""(condition, seed) -> rater."""


class BotError(RuntimeError):
    """The server answered a bot with something a participant could not go on from."""


@dataclass(frozen=True)
class RatingAck:
    """A rating the server acknowledged (answered 200): what was rated and what came next."""

    throw_id: int
    label: str
    phase: str  # the phase of the answer
    next_throw_id: int | None  # the throw the answer showed (None once the run is over)
    acked_at: float = 0.0  # time.time() when the answer arrived


@dataclass
class BotResult:
    """What one simulated participant did.

    ``acknowledged`` lists every rating the server answered with 200, in order; ``unanswered``
    every state-changing call (method, path, JSON body) that got no answer (the connection
    failed or was cut: it may or may not have taken effect); ``last_state`` is the last
    participant state the bot received; ``unavailable`` counts the 503 answers (storage full or
    the database unreachable) the bot waited out and sent again (not errors: the participant
    page does the same).
    """

    index: int
    token: str | None = None
    completed: bool = False
    completion_code: str | None = None
    ratings: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    server_timings: list[dict[str, float]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    runs: list[dict[str, Any]] = field(default_factory=list)
    acknowledged: list[RatingAck] = field(default_factory=list)
    unanswered: list[tuple[str, str, Any]] = field(default_factory=list)
    last_state: dict[str, Any] | None = None
    unavailable: int = 0  # 503 answers waited out (Retry-After) and sent again, as the page does


@dataclass
class BotsReport:
    """All bots together: counts, latencies and errors."""

    results: list[BotResult]
    wall_s: float

    @property
    def latencies_ms(self) -> list[float]:
        """Every rating's latency (ms)."""
        return [x for r in self.results for x in r.latencies_ms]

    @property
    def errors(self) -> list[str]:
        """Every error any bot met."""
        return [f"bot {r.index}: {e}" for r in self.results for e in r.errors]

    def percentile(self, q: float) -> float:
        """The q-th percentile of rating latency (ms); NaN without ratings."""
        lat = self.latencies_ms
        return float(np.percentile(lat, q)) if lat else math.nan

    def summary(self) -> str:
        """A few lines for the terminal."""
        done = sum(r.completed for r in self.results)
        n = len(self.latencies_ms)
        return (
            f"{len(self.results)} bots, {done} completed, {n} ratings in {self.wall_s:.1f} s; "
            f"rating → next state latency p50 {self.percentile(50):.1f} ms, "
            f"p95 {self.percentile(95):.1f} ms, max {max(self.latencies_ms, default=math.nan):.1f}"
            f" ms; {len(self.errors)} errors"
        )


def throw_errors(landing: tuple[float, float], target: tuple[float, float]) -> tuple[float, float]:
    """Signed error along the base→target direction and lateral error across it (m)."""
    t = np.asarray(target, dtype=float)
    d = np.asarray(landing, dtype=float) - t
    norm = float(np.hypot(*t))
    u = t / norm if norm > 0 else np.array([1.0, 0.0])
    return float(d @ u), float(u[0] * d[1] - u[1] * d[0])


class EnrolmentOrder:
    """Lets bots join a study in index order (bot ``i`` after bots ``0 … i−1`` have joined or
    failed to), whatever order their other requests interleave in."""

    def __init__(self) -> None:
        self._next = 0
        self._changed = asyncio.Condition()

    @contextlib.asynccontextmanager
    async def turn(self, index: int) -> AsyncIterator[None]:
        """Wait for bot ``index``'s turn to join; the next bot's turn comes when the block ends."""
        async with self._changed:
            await self._changed.wait_for(lambda: self._next == index)
        try:
            yield
        finally:
            async with self._changed:
                self._next = index + 1
                self._changed.notify_all()


class Bot:
    """One simulated participant against a server."""

    def __init__(
        self,
        client: httpx.AsyncClient,
        study: str,
        index: int,
        think_time: float,
        make_rater: RaterFactory,
        seed: int,
        *,
        fetch_recordings: bool = True,
        max_errors: int = 5,
        deadline: float | None = None,
        admin_token: str | None = None,
        enrolment: EnrolmentOrder | None = None,
    ) -> None:
        self.client = client
        self.enrolment = enrolment
        # With the experimenter token the bot enrols as a test participant (the dashboard's
        # Preview): it goes through the real protocol but stays out of the study's data.
        self.admin_token = admin_token
        self.study = study
        self.result = BotResult(index=index)
        self.think_time = think_time
        self.make_rater = make_rater
        self.rng = random.Random(seed)
        self.seed = seed
        self.fetch_recordings = fetch_recordings
        self.max_errors = max_errors
        self.deadline = deadline
        self._raters: dict[int, LabelRater] = {}

    async def _call(self, method: str, path: str, **kw: Any) -> dict[str, Any]:
        data, _ = await self._call_headers(method, path, **kw)
        return data

    async def _call_headers(
        self, method: str, path: str, **kw: Any
    ) -> tuple[dict[str, Any], httpx.Headers]:
        try:
            response = await self._request(method, path, **kw)
        except httpx.TransportError:
            if method != "GET":
                self.result.unanswered.append((method, path, kw.get("json")))
            raise
        if response.status_code >= 400:
            where = path.split("/api/")[-1].split("/", 2)[0]
            raise BotError(f"{method} {where}/…{path[-30:]}: {response.status_code} "
                           f"{response.text[:200]}")
        data: dict[str, Any] = response.json()
        if "phase" in data:
            self.result.last_state = data
        return data, response.headers

    async def _request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        """The answer to one request; a 503 with ``Retry-After`` is waited out and the same
        request sent again (nothing was changed), up to :data:`MAX_UNAVAILABLE_S` in all."""
        waited = 0.0
        while True:
            response = await self.client.request(method, path, **kw)
            retry = _retry_after(response)
            if retry is None or waited + retry > MAX_UNAVAILABLE_S:
                return response
            self.result.unavailable += 1
            waited += retry
            await asyncio.sleep(retry)

    def _think(self) -> float:
        return self.think_time * self.rng.uniform(0.8, 1.2) if self.think_time > 0 else 0.0

    async def run(self) -> BotResult:
        """Go through the whole protocol; errors are recorded and the bot re-reads its state."""
        try:
            async with (self.enrolment.turn(self.result.index) if self.enrolment is not None
                        else contextlib.nullcontext()):
                joined = await self._join()
        except (BotError, httpx.HTTPError) as exc:
            self.result.errors.append(str(exc))
            return self.result
        token = joined["token"]
        self.result.token = token
        base = f"/api/participants/{token}"
        state: dict[str, Any] | None = None  # None: (re-)read it first
        while len(self.result.errors) < self.max_errors:
            try:
                if state is None:
                    state = await self._call("GET", base)
                # Checked before every step: a resumed participant can already be done (its
                # last request was committed by a server that died before answering).
                if state["phase"] == "done":
                    self.result.completed = bool(state.get("completion_code"))
                    self.result.completion_code = state.get("completion_code")
                    self.result.runs = state.get("runs", [])
                    break
                state = await self._step(base, state)
            except (BotError, httpx.HTTPError) as exc:
                self.result.errors.append(f"{type(exc).__name__}: {exc}")
                await asyncio.sleep(0.2)
                state = None
                continue
            if (self.deadline is not None and time.perf_counter() > self.deadline
                    and state["phase"] != "done"):
                break
        return self.result

    async def _join(self) -> dict[str, Any]:
        if self.admin_token is not None:
            return await self._call(
                "POST", f"/api/admin/studies/{self.study}/preview",
                headers={"Authorization": f"Bearer {self.admin_token}"},
            )
        return await self._call(
            "POST", f"/api/studies/{self.study}/participants",
            json={"external_id": f"bot-{self.seed}-{self.result.index}"},
        )

    async def _step(self, base: str, state: dict[str, Any]) -> dict[str, Any]:
        phase = state["phase"]
        if phase == "consent":
            return await self._call("POST", f"{base}/consent")
        if phase in ("instructions", "break"):
            await asyncio.sleep(min(self._think(), 1.0))
            return await self._call("POST", f"{base}/next", json={"from_phase": phase})
        if phase == "questionnaire":
            answers: dict[str, Any] = {}
            for q in state.get("questionnaire", []):
                if q["kind"] == "scale":
                    answers[q["id"]] = self.rng.randint(1, 5)
                elif q["kind"] == "choice" and q.get("choices"):
                    answers[q["id"]] = self.rng.choice(q["choices"])
                else:
                    answers[q["id"]] = "simulated participant"
            return await self._call(
                "POST", f"{base}/next", json={"from_phase": phase, "answers": answers}
            )
        if phase == "rating":
            return await self._rate(base, state)
        raise BotError(f"unexpected phase {phase!r}")

    async def _rate(self, base: str, state: dict[str, Any]) -> dict[str, Any]:
        throw = state["throw"]
        if throw is None:
            raise BotError("rating phase without a throw")
        if self.fetch_recordings:
            response = await self._request("GET", throw["recording_url"])
            if response.status_code != 200 or not response.content:
                raise BotError(f"recording: {response.status_code}")
        if not throw["shown"]:
            await self._call("POST", f"{base}/throws/{throw['id']}/shown")
        think = self._think()
        await asyncio.sleep(think)
        index = state["condition_index"]
        if index not in self._raters:
            self._raters[index] = self.make_rater(state["condition"], self.seed * 10 + index)
        signed, lateral = throw_errors(tuple(throw["landing"]), tuple(throw["target"]))
        label = self._raters[index].rate(signed, lateral)
        t0 = time.perf_counter()
        new_state, headers = await self._call_headers(
            "POST", f"{base}/throws/{throw['id']}/rating",
            json={"label": label, "response_time_ms": round(think * 1000.0, 1)},
        )
        self.result.latencies_ms.append((time.perf_counter() - t0) * 1000.0)
        self.result.ratings += 1
        nxt = new_state.get("throw")
        self.result.acknowledged.append(RatingAck(
            throw_id=int(throw["id"]), label=label, phase=str(new_state["phase"]),
            next_throw_id=int(nxt["id"]) if nxt else None, acked_at=time.time()))
        timing = parse_server_timing(headers.get("server-timing", ""))
        if timing:
            self.result.server_timings.append(timing)
        return new_state


MAX_UNAVAILABLE_S = 120.0
"""How long in all a bot waits out 503 answers for one request before it counts an error."""


def _retry_after(response: httpx.Response) -> float | None:
    """The seconds a 503 with ``Retry-After`` asks to wait (capped at 8 s, as the page's
    backoff); None for any other answer."""
    if response.status_code != 503:
        return None
    try:
        return min(8.0, max(0.1, float(response.headers.get("retry-after", ""))))
    except ValueError:
        return None


def parse_server_timing(header: str) -> dict[str, float]:
    """``Server-Timing: sim;dur=9.5, record;dur=7.1`` → ``{"sim": 9.5, "record": 7.1}``."""
    out: dict[str, float] = {}
    for part in header.split(","):
        name, _, rest = part.strip().partition(";")
        for param in rest.split(";"):
            key, _, value = param.strip().partition("=")
            if key == "dur" and name:
                with contextlib.suppress(ValueError):
                    out[name] = float(value)
    return out


async def run_bots(
    url: str,
    study: str,
    participants: int,
    think_time: float,
    make_rater: RaterFactory,
    *,
    seed: int = 0,
    fetch_recordings: bool = True,
    timeout: float = 60.0,
    duration: float | None = None,
    admin_token: str | None = None,
) -> BotsReport:
    """Run ``participants`` bots concurrently against the server at ``url``.

    With ``duration`` (s) the bots stop going on once that much time has passed (for load
    measurements); otherwise each goes through the whole protocol. With ``admin_token`` (the
    experimenter's) they enrol as test participants.
    """
    limits = httpx.Limits(max_connections=max(10, participants * 2))
    start = time.perf_counter()
    deadline = start + duration if duration is not None else None
    async with httpx.AsyncClient(base_url=url, timeout=timeout, limits=limits) as client:
        stagger = random.Random(seed)
        enrolment = EnrolmentOrder()

        async def one(i: int) -> BotResult:
            await asyncio.sleep(stagger.uniform(0, think_time) if participants > 1 else 0)
            bot = Bot(client, study, i, think_time, make_rater, seed * 100_003 + i,
                      fetch_recordings=fetch_recordings, deadline=deadline,
                      admin_token=admin_token, enrolment=enrolment)
            return await bot.run()

        results = await asyncio.gather(*(one(i) for i in range(participants)))
    return BotsReport(results=list(results), wall_s=time.perf_counter() - start)
