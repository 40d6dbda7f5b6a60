"""One progress class for every command: off a terminal, one line per tenth of the total, in two formats."""

import io

from ibao_cl.progress import Progress, started


def test_steps_log_a_line_at_each_tenth_only():
    out = io.StringIO()
    progress = Progress("bench", 40, stream=out)
    progress.set(0)
    for _ in range(40):
        progress.update()
    lines = out.getvalue().splitlines()
    assert [line.split(" (")[0] for line in lines] == [f"bench: {4 * k}/40" for k in range(11)]
    assert lines[-1].startswith("bench: 40/40 (100 %), ") and lines[-1].endswith(" s")


def test_frames_give_the_rate_the_eta_and_the_failures():
    out = io.StringIO()
    progress = Progress("apply", unit="frame", stream=out)
    progress.start(4)
    progress.update()
    progress.update(failed=True)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("apply: 1/4 frames (25 %), ") and "frames/s, ETA" in lines[0]
    assert lines[1].endswith(", 1 failed")
    progress.message("a note")
    assert out.getvalue().splitlines()[-1] == "apply: a note"


def test_a_callers_done_and_total():
    out = io.StringIO()
    progress = Progress("reference AO", unit="px", stream=out)
    progress.callback(50, 100)
    progress.callback(100, 100)
    assert [line.split(",")[0] for line in out.getvalue().splitlines()] == ["reference AO: 50/100 (50 %)",
                                                                            "reference AO: 100/100 (100 %)"]


def test_started_shows_the_first_step_at_once(capsys):
    started(7, "profile").close()
    assert capsys.readouterr().err.startswith("profile: 0/7 (0 %), ")
