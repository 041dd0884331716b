"""Suite-wide rule: a skipped test fails the run unless its reason is allowed here.

Test dependencies are plain imports (never skipped when missing), so a broken install fails with the
missing module's name; this hook catches any other skip that would hide a requirement.
"""

from __future__ import annotations

# Reasons a skip is accepted for: none yet (no test needs hardware CI lacks).
ALLOWED_SKIP_REASONS: tuple[str, ...] = ()


def pytest_sessionfinish(session, exitstatus):
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = reporter.stats.get("skipped", []) if reporter is not None else []
    unexpected = [
        report
        for report in skipped
        if not any(reason in str(report.longrepr) for reason in ALLOWED_SKIP_REASONS)
    ]
    if unexpected and exitstatus == 0:
        for report in unexpected:
            reporter.write_line(f"unexpected skip: {report.nodeid}: {report.longrepr}", red=True)
        session.exitstatus = 1
