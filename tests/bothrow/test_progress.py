import io
import subprocess
import sys

from bothrow.progress import ProgressBar, wants_bar


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_no_bar_off_a_terminal_or_when_quiet():
    assert not wants_bar(stream=io.StringIO())
    assert not wants_bar(quiet=True, stream=_Terminal())
    assert wants_bar(stream=_Terminal())
    pipe = io.StringIO()
    with ProgressBar(3, "work", stream=pipe) as bar:
        assert not bar.enabled
        for _ in range(3):
            bar.advance(status="busy")
        bar.print("a line of the command's own")
    assert pipe.getvalue() == "a line of the command's own\n"
    assert bar.completed == 3


def test_a_bar_off_a_terminal_never_imports_rich():
    code = (
        "import io, sys\n"
        "from bothrow.progress import ProgressBar\n"
        "with ProgressBar(2, 'work', stream=io.StringIO()) as bar:\n"
        "    bar.advance(2)\n"
        "print('rich' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_bar_on_a_terminal_counts_and_shows_its_status():
    term = _Terminal()
    with ProgressBar(4, "learning", unit="throws", stream=term) as bar:
        assert bar.enabled
        for i in range(4):
            bar.advance(status=f"success {25 * (i + 1)}%")
        bar.print("checkpoint line")
    text = term.getvalue()
    assert "learning" in text and "4/4" in text and "throws" in text
    assert "success 100%" in text and "checkpoint line" in text


def test_redraws_are_throttled_to_the_frame_rate():
    term = _Terminal()
    with ProgressBar(10_000, "fast", stream=term, fps=1e-3) as bar:
        before = len(term.getvalue())
        for _ in range(10_000):
            bar.advance()  # all within one frame (1000 s): no redraw until the bar closes
        during = len(term.getvalue())
    assert during == before
    assert "10000/10000" in term.getvalue()
