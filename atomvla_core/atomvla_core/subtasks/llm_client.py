"""A minimal client for any OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, Ollama...).

stdlib only (urllib). The API key comes from the environment only and is redacted from every
message this module logs or raises; retries back off exponentially on 429/5xx/timeouts.
"""

from __future__ import annotations

import http.client
import json
import logging
import os
import re
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass
from typing import Callable, Mapping

from atomvla_core.subtasks.schema import AnnotationError

log = logging.getLogger("atomvla.subtasks.llm")

DEFAULT_BASE_URL = "https://api.openai.com/v1"
DEFAULT_MODEL = "gpt-4o"
API_KEY_ENV_VARS = ("ATOMVLA_LLM_API_KEY", "OPENAI_API_KEY")
RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})
_LOOPBACK = {"127.0.0.1", "localhost", "::1"}
_TOKEN_LIKE = re.compile(r"(Bearer\s+)[^\s\"',]+|\bsk-[A-Za-z0-9_\-]{8,}")


class LLMError(AnnotationError):
    """The endpoint could not be used (HTTP error, unreachable, bad answer shape). Reason redacted."""


def redact(text: str, secrets: tuple[str, ...] = ()) -> str:
    """Remove the given secrets and anything shaped like a bearer token or an OpenAI key."""
    for s in secrets:
        if s:
            text = text.replace(s, "***")
    return _TOKEN_LIKE.sub(lambda m: (m.group(1) or "") + "***", text)


@dataclass(frozen=True)
class LLMClientConfig:
    base_url: str = DEFAULT_BASE_URL
    model: str = DEFAULT_MODEL
    timeout_s: float = 120.0
    max_retries: int = 4  # extra tries after the first, on 429/5xx/timeouts/connection errors
    backoff_s: float = 1.0  # first delay; doubles each retry
    max_backoff_s: float = 30.0
    temperature: float = 0.0
    max_tokens: int = 1024
    json_mode: bool = False  # send response_format=json_object (not every server supports it)
    api_key_env: tuple[str, ...] = API_KEY_ENV_VARS


class OpenAIChatClient:
    """POST {base_url}/chat/completions; returns the first choice's message text."""

    def __init__(
        self,
        config: LLMClientConfig = LLMClientConfig(),
        *,
        sleep: Callable[[float], None] = time.sleep,
        env: Mapping[str, str] | None = None,
    ) -> None:
        self.config = config
        self._sleep = sleep
        env = os.environ if env is None else env
        self._key = next((env[k] for k in config.api_key_env if env.get(k)), "")
        url = urllib.parse.urlparse(config.base_url)
        if url.scheme not in ("http", "https") or not url.hostname:
            raise ValueError(f"--base-url {config.base_url!r} is not an http(s) URL (e.g. http://127.0.0.1:8000/v1)")
        if not self._key and url.hostname == "api.openai.com":
            raise ValueError(
                f"no API key for {config.base_url}: set one of {', '.join(config.api_key_env)} in the environment"
            )
        self._url = config.base_url.rstrip("/") + "/chat/completions"
        # A proxy cannot reach this machine's loopback: talk to a local server directly.
        handlers = [urllib.request.ProxyHandler({})] if url.hostname in _LOOPBACK else []
        self._opener = urllib.request.build_opener(*handlers)

    @property
    def model(self) -> str:
        return self.config.model

    def __repr__(self) -> str:  # never shows the key
        return f"OpenAIChatClient(url={self._url!r}, model={self.config.model!r}, key={'set' if self._key else 'none'})"

    def _redact(self, text: str) -> str:
        return redact(text, (self._key,))

    def chat(self, messages: list[dict]) -> str:
        body: dict = {
            "model": self.config.model,
            "messages": messages,
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
        }
        if self.config.json_mode:
            body["response_format"] = {"type": "json_object"}
        data = json.dumps(body).encode()
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self._key:
            headers["Authorization"] = f"Bearer {self._key}"
        attempts = self.config.max_retries + 1
        for attempt in range(attempts):
            retry_after: float | None = None
            try:
                req = urllib.request.Request(self._url, data=data, headers=headers, method="POST")
                with self._opener.open(req, timeout=self.config.timeout_s) as resp:
                    payload = resp.read()
                return self._content(payload)
            except urllib.error.HTTPError as e:
                detail = e.read()[:300].decode("utf-8", "replace") if e.fp else ""
                problem = f"HTTP {e.code} from {self._url}: {' '.join(detail.split())}"
                if e.code not in RETRY_STATUS:
                    hint = " (check the API key variable)" if e.code in (401, 403) else ""
                    raise LLMError(self._redact(problem + hint)) from None
                ra = e.headers.get("Retry-After") if e.headers else None
                retry_after = float(ra) if ra and ra.replace(".", "", 1).isdigit() else None
            except (TimeoutError, socket.timeout):
                problem = f"timeout after {self.config.timeout_s:g} s from {self._url}"
            except (urllib.error.URLError, ConnectionError, http.client.HTTPException, OSError) as e:
                reason = getattr(e, "reason", e)
                if isinstance(reason, (TimeoutError, socket.timeout)):
                    problem = f"timeout after {self.config.timeout_s:g} s from {self._url}"
                else:
                    problem = f"cannot reach {self._url}: {reason}"
            problem = self._redact(problem)
            if attempt + 1 >= attempts:
                raise LLMError(f"{problem} (gave up after {attempts} tries)")
            delay = min(self.config.max_backoff_s, self.config.backoff_s * 2**attempt)
            if retry_after is not None:
                delay = min(self.config.max_backoff_s, max(delay, retry_after))
            log.warning("LLM request failed (%s); retry %d/%d in %.1f s", problem, attempt + 1, attempts - 1, delay)
            self._sleep(delay)
        raise AssertionError("unreachable")

    def _content(self, payload: bytes) -> str:
        try:
            doc = json.loads(payload)
            content = doc["choices"][0]["message"]["content"]
        except (ValueError, KeyError, IndexError, TypeError):
            excerpt = " ".join(payload[:200].decode("utf-8", "replace").split())
            raise LLMError(
                self._redact(f"{self._url} answered without choices[0].message.content: '{excerpt}'")
            ) from None
        if isinstance(content, list):  # content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str):
            raise LLMError(f"{self._url} answered with non-text content")
        return content
