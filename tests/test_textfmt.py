"""The text formats shared by the CLI, the web pages and the report (engine/textfmt.py)."""

from fraglab.engine.textfmt import fmt_eta


def test_eta_minutes_then_hours():
    # m:ss below an hour, h:mm:ss from an hour on: 3725 s = 1 h 2 min 5 s
    assert [fmt_eta(s) for s in (None, 0, 59.6, 61, 3599, 3600, 3725)] == [
        "?",
        "0:00",
        "1:00",
        "1:01",
        "59:59",
        "1:00:00",
        "1:02:05",
    ]
