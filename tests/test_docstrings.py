"""Every component of :mod:`robocordic.hdl` documents itself as Amaranth's ``lib.stream.Signature``
does: a numpydoc ``Parameters`` section naming each constructor argument, and a ``Members`` section
listing each port of its signature with its direction (``name : In(...)`` / ``name : Out(...)``).

The ports are read from a built instance's signature, so a port added without its line fails here.
"""

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest
from amaranth.hdl import Fragment, signed
from amaranth.lib import wiring

import robocordic.hdl
from robocordic.gen.ne_dataflow import dataflow_plan
from robocordic.gen.testrobots import chain
from robocordic.hdl.dataflow import DataflowCore
from robocordic.hdl.dataflow_dynamics import DataflowDynamics
from robocordic.gen.ik_plan import build_ik_plan
from robocordic.gen.program import dynamics_program, recurrence_program
from robocordic.gen.robot import load_robot
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.credit import CreditFifo
from robocordic.hdl.delay import DelayLine, TappedDelayLine
from robocordic.hdl.host_link import FrameParser, HostLink
from robocordic.hdl.host_top import HostTop
from robocordic.hdl.io_shell import SerialIoShell
from robocordic.hdl.pipeline import IKPipeline
from robocordic.hdl.shuffle import InverseShuffle, ShuffleNetwork
from robocordic.hdl.simd import SimdArray
from robocordic.hdl.simd_dynamics import SimdDynamics
from robocordic.hdl.uart import UartRx, UartTx


def _components():
    found = []
    for info in pkgutil.iter_modules(robocordic.hdl.__path__):
        module = importlib.import_module(f"robocordic.hdl.{info.name}")
        for obj in vars(module).values():
            if (inspect.isclass(obj) and issubclass(obj, wiring.Component)
                    and obj.__module__ == module.__name__ and not obj.__name__.startswith("_")):
                found.append(obj)
    return found


#: One small instance of every public component (built in the test, not at collection).
SMALL = {
    "CordicPE": lambda: CordicPE(CordicConfig(width=12, frac=8)),
    "CreditFifo": lambda: CreditFifo(8, credits=4),
    "TappedDelayLine": lambda: TappedDelayLine(signed(8), (1, 3)),
    "DelayLine": lambda: DelayLine(signed(8), 3),
    "SerialIoShell": lambda: SerialIoShell(CreditFifo(8, credits=4)),
    "InverseShuffle": lambda: InverseShuffle(4, signed(8)),
    "ShuffleNetwork": lambda: ShuffleNetwork(4, signed(8)),
    "SimdArray": lambda: SimdArray(recurrence_program("vecsum", "forward", 4, lanes=4, width=16)),
    "SimdDynamics": lambda: SimdDynamics(dynamics_program(load_robot("puma560")), load_robot("puma560")),
    "IKPipeline": lambda: IKPipeline(build_ik_plan("puma560", arch="serial")),
    "UartTx": lambda: UartTx(4),
    "UartRx": lambda: UartRx(4),
    "FrameParser": lambda: FrameParser(12),
    "HostLink": lambda: HostLink(signed(8), 9),
    "HostTop": lambda: HostTop(CordicPE(CordicConfig(width=12, frac=8)), 4),
    "DataflowCore": lambda: DataflowCore(dataflow_plan(chain(1, seed=2), multipliers=4, width=16)),
    "DataflowDynamics": lambda: DataflowDynamics(dataflow_plan(chain(1, seed=2), multipliers=4, width=16),
                                                 chain(1, seed=2)),
}


def _section(doc, title):
    match = re.search(rf"^{title}\n-+\n(.*?)(?=^\w[\w ]*\n-+\n|\Z)", doc, re.S | re.M)
    return match.group(1) if match else None


@pytest.mark.parametrize("cls", _components(), ids=lambda c: c.__name__)
def test_component_has_parameters_and_members(cls):
    doc = inspect.getdoc(cls) or ""
    params = _section(doc, "Parameters")
    assert params is not None and _section(doc, "Members") is not None, cls.__name__
    for name in list(inspect.signature(cls.__init__).parameters)[1:]:
        assert re.search(rf"^(\w+, )*{name}\b", params, re.M), f"{cls.__name__}: parameter {name} undocumented"


def test_every_component_is_instantiated_here():
    assert {c.__name__ for c in _components()} <= set(SMALL)


@pytest.mark.parametrize("name", SMALL)
def test_members_list_every_port_with_its_direction(name):
    component = SMALL[name]()
    assert type(component).__name__ == name
    Fragment.get(component, None)       # it elaborates (and Amaranth does not warn it went unused)
    members = _section(inspect.getdoc(type(component)), "Members")
    for name, member in component.signature.members.items():
        flow = member.flow.name          # "In" / "Out"
        assert re.search(rf"^{name}\s*:\s*(``)?{flow}\(", members, re.M), \
            f"{type(component).__name__}: port {name} ({flow}) not in Members"


def _cross_references():
    root = Path(robocordic.__file__).resolve().parents[1]
    role = re.compile(r":(?:mod|class|func|data|attr|meth|exc|obj):`~?(robocordic\.[\w.]+)`")
    for folder in ("robocordic", "hdl", "sim", "gen"):
        for path in sorted((root / folder).rglob("*.py")):
            for target in role.findall(path.read_text()):
                yield f"{path.relative_to(root)}: {target}"


def _resolves(target):
    parts = target.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for name in parts[k:]:
            if not hasattr(obj, name):
                # a dataclass field without a default is an instance attribute only
                fields = getattr(obj, "__dataclass_fields__", {})
                return name in fields
            obj = getattr(obj, name)
        return True
    return False


def test_cross_references_resolve():
    """Every ``:role:`robocordic....``` in the library names something that exists, so a moved
    name cannot leave a stale reference behind."""
    refs = list(_cross_references())
    assert len(refs) > 100
    stale = [ref for ref in refs if not _resolves(ref.split(": ")[1])]
    assert not stale, stale
