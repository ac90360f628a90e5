"""The ``openai`` policy: an MLLM navigator over any OpenAI-compatible Chat Completions server.

Request (one per decision, vln-ce-evaluation.md §5): the prompt's system text as the system
message, its interleaved user parts (captions, base64 JPEG ``data:`` image URLs with a ``detail``
level, the text prompt) as one user message, ``response_format`` a strict ``json_schema`` whose
``action`` is an enum of the allowed ids plus ``"stop"`` (``Prompt.response_format()``: the
options, and the Supplementary / visited TopoGraph places when those inputs are on), ``reasoning_effort`` and
``max_completion_tokens`` (thousands: reasoning tokens count against it). No ``temperature``
(GPT-5 models accept only the default).

Connection: ``base_url`` from params, else ``OPENAI_BASE_URL``, else the official endpoint; the
key from the environment variable named by ``api_key_env`` (``OPENAI_API_KEY``). Transport
errors are retried by **tenacity** (the client's own ``max_retries`` is 0, so every retry is
counted here): timeouts, connection errors, HTTP 429 and 5xx, up to ``max_retries`` retries with
exponential backoff (``backoff_initial_s`` doubling up to ``backoff_max_s``, or the server's
``Retry-After`` when it is shorter than ``backoff_max_s``). Other 4xx errors are not retried.

Fallback rules (each logged in ``Decision.fallback`` and counted per episode):

* ``finish_reason: "length"`` or empty content: **one** retry of the request with the budget
  doubled (``length_retry_factor``); if that is still truncated/empty -> ``"length"`` /
  ``"empty"``.
* content that is not a JSON object with an ``action`` (after a lenient pass that takes the
  first ``{...}`` block, e.g. a reply wrapped in a code fence) -> ``"invalid_json"``.
* an ``action`` that is neither ``"stop"`` nor an allowed id -> ``"id_not_offered"``.
* retries exhausted / a non-retryable API error -> ``"error"``.

In every fallback case the agent takes the **first unvisited option** in the prompt's order
(with VisitInfo off it cannot know which are visited, so simply the first option), or STOP when
nothing is offered. This keeps a bad reply from ending an episode (AO-Planner stops on a parse
failure, MapGPT takes option A; we prefer exploring, like AO-Planner's "first option" rule for
a bad id).

Usage per decision: prompt, completion and reasoning tokens, cached prompt tokens, cost (USD
from the per-model price table, per 1M tokens: input, cached input, output; reasoning billed as
output), latency (seconds of HTTP calls), ``calls`` (HTTP requests made, retries included),
``retries`` and ``cached`` (replies replayed from the :class:`ReplyCache`, which cost nothing).
"""

from __future__ import annotations

import json
import os
import re
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pipeline.nav.policies.base import Decision, empty_usage
from pipeline.nav.policies.cache import ReplyCache, request_key

if TYPE_CHECKING:  # pragma: no cover
    from pipeline.nav.prompt import NavigatorState, Prompt

REASONING_EFFORTS = ("", "none", "minimal", "low", "medium", "high")


@dataclass(frozen=True)
class Price:
    """USD per 1M tokens."""

    input: float
    output: float
    cached_input: float | None = None


@dataclass(frozen=True)
class OpenAIConfig:
    """Settings of the ``openai`` policy (``nav`` params keys of the same names)."""

    model: str = "gpt-5-mini"
    base_url: str = ""  # "" -> OPENAI_BASE_URL, else the official endpoint
    api_key_env: str = "OPENAI_API_KEY"
    reasoning_effort: str = "low"  # "" omits the parameter (servers that do not know it)
    max_completion_tokens: int = 4000
    length_retry_factor: float = 2.0
    timeout_s: float = 60.0
    max_retries: int = 4
    backoff_initial_s: float = 1.0
    backoff_max_s: float = 30.0
    prices: dict[str, Price] = field(default_factory=dict)


def price_table(raw: dict[str, dict[str, float]]) -> dict[str, Price]:
    """``{model: {input, output, cached_input?}}`` (USD per 1M tokens) -> :class:`Price` records."""
    return {m: Price(float(p["input"]), float(p["output"]),
                     None if p.get("cached_input") is None else float(p["cached_input"])) for m, p in raw.items()}


def cost_usd(usage: dict[str, Any], price: Price | None) -> float:
    """Cost of one reply's ``usage`` block in USD (0 when the model has no price entry)."""
    if price is None:
        return 0.0
    prompt = int(usage.get("prompt_tokens") or 0)
    cached = int(((usage.get("prompt_tokens_details") or {}).get("cached_tokens")) or 0)
    completion = int(usage.get("completion_tokens") or 0)
    cached_price = price.input if price.cached_input is None else price.cached_input
    return ((prompt - cached) * price.input + cached * cached_price + completion * price.output) / 1e6


# ------------------------------------------------------------------ prompt -> request

def allowed_ids(prompt: "Prompt") -> list[int]:
    """Node ids the reply may name (the prompt's action enum without "stop"), options first."""
    return [int(a) for a in prompt.allowed_actions if not (isinstance(a, str) and a.lower() == "stop")]


def build_request(prompt: "Prompt", cfg: OpenAIConfig, budget: int) -> dict[str, Any]:
    """The Chat Completions request body (everything that goes into the cache key).

    ``prompt.messages()`` (system + one user message of text and image parts) and
    ``prompt.response_format()`` (strict ``json_schema``) come from :mod:`pipeline.nav.prompt`.
    """
    req: dict[str, Any] = {
        "model": cfg.model,
        "messages": prompt.messages(),
        "response_format": prompt.response_format(),
        "max_completion_tokens": int(budget),
    }
    if cfg.reasoning_effort:
        req["reasoning_effort"] = cfg.reasoning_effort
    return req


# ------------------------------------------------------------------ reply -> decision

_JSON_BLOCK = re.compile(r"\{.*\}", re.DOTALL)


def parse_reply(content: str) -> dict[str, Any] | None:
    """The JSON object of a reply (strict, then the first ``{...}`` block), or ``None``."""
    for text in (content, *(m.group(0) for m in [_JSON_BLOCK.search(content)] if m)):
        try:
            obj = json.loads(text)
        except ValueError:
            continue
        if isinstance(obj, dict):
            return obj
    return None


def normalise_action(value: Any, ids: list[int]) -> int | str | None:
    """``"stop"`` or an allowed id from a reply's action value (int, "3", "Place 3"), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, str):
        s = value.strip().strip(".").lower()
        if s == "stop":
            return "stop"
        m = re.fullmatch(r"(?:place\s*)?(-?\d+)", s)
        if not m:
            return None
        value = int(m.group(1))
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, int) and value in ids:
        return value
    return None


def fallback_action(state: "NavigatorState", visit_info: bool) -> int | str:
    """First unvisited option in prompt order (first option when VisitInfo is off), else stop."""
    if not state.options:
        return "stop"
    if visit_info:
        for o in state.options:
            if not o.visited:
                return int(o.node_id)
    return int(state.options[0].node_id)


class _Retryable(Exception):
    """A transport error worth retrying (timeout, connection, 429, 5xx)."""

    def __init__(self, cause: Exception, retry_after: float | None):
        super().__init__(str(cause))
        self.cause = cause
        self.retry_after = retry_after


class OpenAIPolicy:
    """MLLM navigator over an OpenAI-compatible server, with the reply cache and fallbacks."""

    def __init__(self, cfg: OpenAIConfig, cache: ReplyCache | None = None, visit_info: bool = True,
                 client: Any = None):
        self.cfg = cfg
        self.cache = cache
        self.visit_info = visit_info
        self.name = f"openai:{cfg.model}"
        self._client = client
        self._client_lock = threading.Lock()

    # -- connection
    def client(self) -> Any:
        """The official ``openai.OpenAI`` client (created on first use; thread-safe)."""
        with self._client_lock:
            if self._client is None:
                from openai import OpenAI

                key = os.environ.get(self.cfg.api_key_env, "")
                if not key:
                    from pipeline.io import InputError

                    raise InputError(f"nav.api_key_env: environment variable {self.cfg.api_key_env} is not set "
                                     "(needed by nav.policy=openai unless every reply is in the cache)")
                base_url = self.cfg.base_url or os.environ.get("OPENAI_BASE_URL") or None
                self._client = OpenAI(api_key=key, base_url=base_url, timeout=self.cfg.timeout_s, max_retries=0)
            return self._client

    def _post(self, request: dict[str, Any]) -> dict[str, Any]:
        import openai

        try:
            resp = self.client().chat.completions.create(**request, timeout=self.cfg.timeout_s)
        except (openai.APITimeoutError, openai.APIConnectionError) as exc:
            raise _Retryable(exc, None) from exc
        except openai.APIStatusError as exc:
            if exc.status_code == 429 or exc.status_code >= 500:
                ra = exc.response.headers.get("retry-after") if exc.response is not None else None
                try:
                    retry_after = float(ra) if ra is not None else None
                except ValueError:
                    retry_after = None
                raise _Retryable(exc, retry_after) from exc
            raise
        return resp.model_dump(mode="json")

    def _wait(self, attempt: int, exc: _Retryable) -> float:
        backoff = min(self.cfg.backoff_max_s, self.cfg.backoff_initial_s * 2 ** (attempt - 1))
        if exc.retry_after is not None and exc.retry_after <= self.cfg.backoff_max_s:
            return max(backoff, exc.retry_after)
        return backoff

    def complete(self, request: dict[str, Any], usage: dict[str, Any], log: list[dict[str, Any]]) -> dict[str, Any]:
        """The chat-completion JSON for ``request``: from the cache, else over HTTP with retries.

        Adds calls, retries, latency, tokens and cost to ``usage``; appends one entry per HTTP
        attempt or cache hit to ``log``. Raises the last error once retries are exhausted.
        """
        key = request_key(request)
        if self.cache is not None:
            rec = self.cache.get(key)
            if rec is not None:
                usage["cached"] += 1
                response = rec["response"]
                self._count_tokens(usage, response, charge=False)
                log.append({"event": "cache_hit", "key": key})
                return response
        from tenacity import RetryError, Retrying, retry_if_exception_type, stop_after_attempt

        def wait(retry_state: Any) -> float:
            return self._wait(retry_state.attempt_number, retry_state.outcome.exception())

        def before_sleep(retry_state: Any) -> None:
            usage["retries"] += 1
            exc = retry_state.outcome.exception()
            log.append({"event": "retry", "attempt": retry_state.attempt_number, "error": str(exc.cause)[:200]})

        def attempt() -> tuple[dict[str, Any], float]:
            t0 = time.perf_counter()
            usage["calls"] += 1
            try:
                return self._post(request), time.perf_counter() - t0
            finally:
                usage["latency_s"] += time.perf_counter() - t0

        try:
            response, latency = Retrying(
                stop=stop_after_attempt(self.cfg.max_retries + 1),
                wait=wait,
                retry=retry_if_exception_type(_Retryable),
                before_sleep=before_sleep,
                reraise=False,
            )(attempt)
        except RetryError as exc:
            last = exc.last_attempt.exception()
            raise (last.cause if isinstance(last, _Retryable) else last) from None
        self._count_tokens(usage, response, charge=True)
        if self.cache is not None:
            self.cache.put(key, response, self.cfg.model, latency)
        log.append({"event": "http", "key": key, "latency_s": round(latency, 4)})
        return response

    def _count_tokens(self, usage: dict[str, Any], response: dict[str, Any], charge: bool) -> None:
        u = response.get("usage") or {}
        usage["prompt_tokens"] += int(u.get("prompt_tokens") or 0)
        usage["completion_tokens"] += int(u.get("completion_tokens") or 0)
        usage["reasoning_tokens"] += int(((u.get("completion_tokens_details") or {}).get("reasoning_tokens")) or 0)
        if charge:
            usage["cost_usd"] += cost_usd(u, self.cfg.prices.get(self.cfg.model))

    # -- the Policy interface
    def decide(self, state: "NavigatorState", prompt: "Prompt") -> Decision:
        """One decision: request (cached or HTTP), one budget retry on length/empty, fallbacks."""
        import openai

        usage = empty_usage()
        log: list[dict[str, Any]] = []
        ids = allowed_ids(prompt)
        budget = self.cfg.max_completion_tokens
        content = ""
        for budget_try in range(2):
            request = build_request(prompt, self.cfg, budget)
            try:
                response = self.complete(request, usage, log)
            except (_Retryable, openai.OpenAIError) as exc:
                return self._fallback(state, "error", f"API error: {exc}"[:300], None, usage, log)
            choice = (response.get("choices") or [{}])[0]
            content = ((choice.get("message") or {}).get("content")) or ""
            finish = choice.get("finish_reason")
            if finish == "length" or not content.strip():
                reason = "length" if finish == "length" else "empty"
                log.append({"event": reason, "budget": budget})
                if budget_try == 0:
                    budget = int(round(budget * self.cfg.length_retry_factor))
                    continue
                return self._fallback(state, reason, f"reply {reason} at budget {budget}", content or None, usage, log)
            break
        obj = parse_reply(content)
        if obj is None or "action" not in obj:
            return self._fallback(state, "invalid_json", "reply is not a JSON object with an action", content, usage, log)
        action = normalise_action(obj["action"], ids)
        thought = str(obj.get("thought", ""))
        if action is None:
            return self._fallback(state, "id_not_offered", f"action {obj['action']!r} not in {ids}", content, usage, log,
                                  thought)
        usage["log"] = log
        return Decision(action=action, thought=thought, raw=content, fallback=None, usage=usage)

    def _fallback(self, state: "NavigatorState", reason: str, why: str, raw: str | None, usage: dict[str, Any],
                  log: list[dict[str, Any]], thought: str = "") -> Decision:
        action = fallback_action(state, self.visit_info)
        log.append({"event": "fallback", "reason": reason, "detail": why, "action": action})
        usage["log"] = log
        text = f"[fallback {reason}: {why}; took {action}]" + (f" {thought}" if thought else "")
        return Decision(action=action, thought=text, raw=raw, fallback=reason, usage=usage)
