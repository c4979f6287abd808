import io
import sys

from eventvo.progress import LOG_INTERVAL_S, progress_bar


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


def _run(monkeypatch, tty: bool) -> str:
    stream = _Stream(tty)
    monkeypatch.setattr(sys, "stderr", stream)
    with progress_bar(1000, desc="work", unit="it", file=stream) as bar:
        for _ in range(1000):
            bar.update(1)
    return stream.getvalue()


def test_a_log_file_gets_the_start_and_the_end_only(monkeypatch):
    text = _run(monkeypatch, tty=False)
    assert text.count("\r") <= 2 and "1000/1000" in text
    with progress_bar(10, desc="x", unit="it", file=io.StringIO()) as bar:
        assert bar.mininterval == LOG_INTERVAL_S


def test_a_terminal_gets_a_redrawn_bar(monkeypatch):
    stream = _Stream(True)
    monkeypatch.setattr(sys, "stderr", stream)
    with progress_bar(10, desc="x", unit="it", file=stream) as bar:
        assert bar.mininterval < 1.0 and bar.dynamic_ncols


def test_disabled_bar_writes_nothing(monkeypatch):
    stream = _Stream(False)
    monkeypatch.setattr(sys, "stderr", stream)
    with progress_bar(10, desc="x", unit="it", disable=True, file=stream) as bar:
        bar.update(10)
    assert stream.getvalue() == ""
