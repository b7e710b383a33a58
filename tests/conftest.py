"""Helpers shared by several test modules.

* ``cli`` - run the ``robocordic`` command in-process (:func:`robocordic.gen.cli.main`): ``cli.ok(argv)``
  expects success and returns stdout, ``cli.error(argv)`` expects a user error (exit status 2, one
  ``robocordic: error:`` line, no traceback) and returns stderr.
* ``in_tmp`` - run the test in its own temporary directory (``build/`` is created there).
* ``add_one`` - a tiny stream component class (:class:`AddOne`) for emission, port and waveform
  tests; ``inspected_add_one`` - an instance that is only inspected.

The tests of :data:`RUN_FIRST` (a minute or more each) are collected first, so that under
pytest-xdist they do not start last and end the run alone.
"""

import pytest
from amaranth.hdl import Fragment, Module, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from robocordic.gen.cli import main


#: Node-id prefixes (under ``tests/``) of the longest tests: whole IK pipelines under Verilator and
#: the Amaranth simulator.
RUN_FIRST = ("test_verilator.py::test_ik_pipeline_identical", "test_pipeline.py::test_puma_rtl_equals_model")


def pytest_collection_modifyitems(config, items):
    # (a stable sort: the order is otherwise the collection's)
    items.sort(key=lambda item: not item.nodeid.split("tests/")[-1].startswith(RUN_FIRST))


class CliRunner:
    """``robocordic`` in-process, its output captured by pytest's ``capsys``."""

    def __init__(self, capsys):
        self.capsys = capsys

    def run(self, argv):
        """Exit status, stdout and stderr of ``robocordic argv``."""
        code = main(argv)
        out, err = self.capsys.readouterr()
        return code, out, err

    def ok(self, argv):
        """Run a command expected to succeed; return its stdout."""
        code, out, err = self.run(argv)
        assert code in (0, None), err
        return out

    def error(self, argv):
        """Run a command expected to fail as a user error; return its stderr."""
        code, _out, err = self.run(argv)
        assert code == 2, err
        assert err.startswith("robocordic: error: ") and "Traceback" not in err
        return err


@pytest.fixture
def cli(capsys):
    return CliRunner(capsys)


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


PAYLOAD = data.StructLayout({"a": signed(8), "b": signed(8)})


class AddOne(wiring.Component):
    """A one-stage stream pipeline: o.a = i.a + 1, o.b = i.b, with back-pressure; the ``flag`` output
    stream is ``always_ready`` (its ``ready`` is a Const member that port lists must skip)."""

    def __init__(self):
        super().__init__({
            "i": In(stream.Signature(PAYLOAD)),
            "o": Out(stream.Signature(PAYLOAD)),
            "flag": Out(stream.Signature(1, always_ready=True)),
            "count": Out(8),
        })

    def elaborate(self, platform):
        m = Module()
        with m.If(self.o.ready | ~self.o.valid):
            m.d.sync += [self.o.valid.eq(self.i.valid),
                         self.o.payload.a.eq(self.i.payload.a + 1),
                         self.o.payload.b.eq(self.i.payload.b)]
            with m.If(self.i.valid):
                m.d.sync += self.count.eq(self.count + 1)
        m.d.comb += [self.i.ready.eq(self.o.ready | ~self.o.valid),
                     self.flag.valid.eq(self.o.valid),
                     self.flag.payload.eq(self.o.payload.a[0])]
        return m


@pytest.fixture
def add_one():
    return AddOne


@pytest.fixture
def inspected_add_one():
    """An AddOne that is only inspected, elaborated once so Amaranth does not warn it went unused."""
    dut = AddOne()
    Fragment.get(dut, None)
    return dut
