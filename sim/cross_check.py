"""Cross-simulation: the emitted Verilog under Verilator against the Amaranth simulator, cycle for cycle.

:func:`cross_check` runs both simulators on the same stimulus (:func:`robocordic.sim.testbench.run_stream` and
:func:`robocordic.sim.verilator.run_verilator`, the same seeded coins and payloads) with per-cycle recording and
compares every cycle's ``valid``/``ready``/payload on both streams; :class:`CrossCheck` holds both
runs and the differences.
"""

from dataclasses import dataclass, field

from robocordic.hdl.ports import port_members
from robocordic.sim.stream_run import StreamRun
from robocordic.sim.testbench import run_stream
from robocordic.sim.verilator import build_verilator, run_verilator

__all__ = ["CrossCheck", "cross_check"]


@dataclass
class CrossCheck:
    """Result of :func:`cross_check`: both runs and the cycles where they differ."""

    amaranth: StreamRun
    verilator: StreamRun
    mismatches: list = field(default_factory=list)   # (cycle, field, amaranth value, verilator value)

    @property
    def identical(self):
        return not self.mismatches

    def describe(self, limit=10):
        if self.identical:
            return (f"identical over {self.amaranth.cycles} cycles "
                    f"({len(self.amaranth.outputs)} outputs)")
        lines = [f"{len(self.mismatches)} mismatches; first {min(limit, len(self.mismatches))}:"]
        for cycle, name, a, v in self.mismatches[:limit]:
            a_text = f"{a:#x}" if isinstance(a, int) else repr(a)
            v_text = f"{v:#x}" if isinstance(v, int) else repr(v)
            lines.append(f"  cycle {cycle}: {name}: amaranth {a_text}, verilator {v_text}")
        return "\n".join(lines)


def _static_setup(component, static):
    """A ``run_stream`` ``setup`` driving the same static inputs as the Verilator harness."""
    if not static:
        return None
    by_name = {name: value for name, value, is_input in port_members(component) if is_input}

    def setup(ctx):
        for name, value in static.items():
            ctx.set(by_name[name], int(value))
    return setup


def cross_check(component, inputs, *, in_stream="i", out_stream="o", n_outputs=None,
                in_valid_prob=1.0, out_ready_prob=1.0, seed=0, max_cycles=None, static=None,
                name=None, build_root=None, verilog=None):
    """Simulate ``component`` with Amaranth (:func:`robocordic.sim.testbench.run_stream`) and with Verilator on
    the same stimulus, recording every cycle, and compare.

    Every cycle's input valid/payload/ready and output valid/ready/payload (raw bits, also when not
    valid) must be equal, as must the cycle count.  ``verilog`` replaces the emitted Verilog on the
    Verilator side (to check a netlist written by another tool).  Returns a :class:`CrossCheck`.
    """
    kwargs = dict(in_stream=in_stream, out_stream=out_stream, n_outputs=n_outputs,
                  in_valid_prob=in_valid_prob, out_ready_prob=out_ready_prob, seed=seed,
                  max_cycles=max_cycles)
    model = build_verilator(component, in_stream=in_stream, out_stream=out_stream, name=name,
                            build_root=build_root, verilog=verilog)
    vrun = run_verilator(component, inputs, record=True, static=static, model=model, **kwargs)
    arun = run_stream(component, inputs, record=True, setup=_static_setup(component, static), **kwargs)
    mismatches = []
    if arun.cycles != vrun.cycles:
        mismatches.append((min(arun.cycles, vrun.cycles), "cycles", arun.cycles, vrun.cycles))
    fields = ("in_valid", "in_payload", "in_ready", "out_valid", "out_ready", "out_payload")
    for a, v in zip(arun.trace, vrun.trace):
        for f in fields:
            if getattr(a, f) != getattr(v, f):
                mismatches.append((a.cycle, f, getattr(a, f), getattr(v, f)))
    if arun.outputs != vrun.outputs:
        mismatches.append((None, "outputs", len(arun.outputs), len(vrun.outputs)))
    return CrossCheck(arun, vrun, mismatches)
