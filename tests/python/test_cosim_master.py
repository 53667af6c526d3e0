"""The fmpy master's FMI log callback (cosim/uvms_cosim/master.py) takes what an FMU may pass:
NULL for the instance name, the category or the message, and bytes that are not UTF-8. An
exception there would be lost inside ctypes, and the message with it."""
import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / "cosim"))
from fmpy.fmi2 import fmi2CallbackLoggerTYPE  # noqa: E402

from uvms_cosim import master  # noqa: E402


def test_null_arguments_print_a_question_mark(capsys):
    master._record(None, None, 1, None, None)
    assert capsys.readouterr().out == "[warning] ?: ?\n"


def test_null_arguments_reach_the_sink():
    got = []
    master.register_log_sink("nulls", lambda *a: got.append(a))
    try:
        master._record(None, b"nulls", 3, None, None)
        master._record(None, b"nulls", 0, b"logAll", b"bad \xff byte")
    finally:
        master.register_log_sink("nulls", None)
    assert got == [(3, "?", "?"), (0, "logAll", "bad \ufffd byte")]


def test_null_pointers_through_ctypes(capsys):
    # as the C logger proxy calls it: NULL char pointers arrive as None
    fmi2CallbackLoggerTYPE(master._record)(None, None, 4, None, None)
    assert capsys.readouterr().out == "[fatal] ?: ?\n"
