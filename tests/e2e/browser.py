"""Debian's Chromium driven by Playwright (its own browser download is not used)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from playwright.sync_api import Browser, Page, sync_playwright

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--no-first-run", "--disable-sync"]


# Every frame reports what the Content-Security-Policy blocked (backend/api/security.py).
REPORT_CSP = """document.addEventListener("securitypolicyviolation", (e) => console.error(
  `CSP blocked ${e.effectiveDirective} ${e.blockedURI || "inline"} in ${location.pathname}`));"""


def watch_csp(page: Page, blocked: list[str] | None = None) -> list[str]:
    """Collects the page's (and its frames') CSP violations from its next load on, into
    `blocked` (a new list if None), and returns that list."""
    blocked = [] if blocked is None else blocked
    page.add_init_script(REPORT_CSP)
    page.on("console", lambda m: blocked.append(m.text) if m.text.startswith("CSP blocked")
            else None)
    return blocked


@contextmanager
def chromium() -> Iterator[Browser]:
    if not CHROMIUM.exists():
        raise RuntimeError("Chromium is missing: `make browser` installs Debian's package")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS)
        try:
            yield browser
        finally:
            browser.close()
