"""Cross-simulation of the emitted Verilog with Verilator, cycle for cycle against the Amaranth simulator.

The emitted Verilog is what users take into their FPGA flows, so it must behave exactly like the
Amaranth design we simulated.  :func:`run_verilator` drives a component's Verilog (:func:`emit_top_verilog`,
the text :func:`robocordic.gen.emit.emit_verilog` writes) with the same stimulus :func:`robocordic.sim.testbench.run_stream` uses - the same
seeded per-cycle input-valid and output-ready coins, the same payload sequence - through a generated C++
harness, and returns a :class:`robocordic.sim.stream_run.StreamRun`, so callers can swap simulators.
:func:`robocordic.sim.cross_check.cross_check` runs both simulators with per-cycle recording and compares every
cycle's ``valid``/``ready``/payload on both streams.

Verilator is also much faster than the Python simulator on big designs (~65x on 25 PEs x 24 stages), so
:func:`run_verilator` doubles as the ``--backend verilator`` of evaluation commands for large sweeps.

Builds are cached under ``build/verilator/<name>-<hash>/`` keyed on the Verilog text, the harness and the
Verilator version: the same design is compiled once, whatever the stimulus.

Requirements: the ``verilator`` executable (Debian package ``verilator``; 5.006 tested) and a C++
compiler.  :func:`verilator_available` tells whether both are present.
"""

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from amaranth.back import verilog as verilog_backend
from amaranth.hdl import Shape, ShapeCastable

from robocordic.hdl.ports import ports_of
from robocordic.sim.stream_run import (CycleRecord, StreamRun, design_timing, flatten_payload,
                                       payload_shape, payload_to_python, stream_coins)

__all__ = ["verilator_available", "verilator_version", "require_verilator", "VerilatorModel",
           "build_verilator", "run_verilator", "emit_top_verilog", "stream_coins", "verilator_name",
           "DEFAULT_BUILD_ROOT"]

#: Where the compiled models are cached (relative to the working directory).
DEFAULT_BUILD_ROOT = Path("build", "verilator")


# --- tool discovery -----------------------------------------------------------------------------------

def _verilator():
    return shutil.which("verilator")


def verilator_available():
    """True when ``verilator`` and a C++ compiler are on PATH."""
    return _verilator() is not None and (shutil.which("c++") or shutil.which("g++")) is not None


def verilator_version():
    """``"Verilator 5.006 ..."`` or ``None``."""
    path = _verilator()
    if path is None:
        return None
    out = subprocess.run([path, "--version"], capture_output=True, text=True)
    return out.stdout.strip() or None


def require_verilator():
    """Raise ``RuntimeError`` with installation advice when Verilator is missing."""
    if _verilator() is None:
        raise RuntimeError("verilator not found on PATH: apt-get install verilator (Debian/Ubuntu) "
                           "or see https://verilator.org")
    if shutil.which("c++") is None and shutil.which("g++") is None:
        raise RuntimeError("no C++ compiler (c++/g++) on PATH: Verilator needs one to build the model")


def verilator_name(name):
    """Verilator's C++ member name of a Verilog port: ``__`` becomes ``___05F`` (e.g. ``i__payload`` is
    ``i___05Fpayload``); other characters outside ``[A-Za-z0-9_]`` become ``__0<hex>``."""
    out = []
    index = 0
    while index < len(name):
        char = name[index]
        if char.isalnum() and (index > 0 or char.isalpha()):
            out.append(char)
        elif char == "_":
            if index + 1 < len(name) and name[index + 1] == "_":
                out.append("___05F")
                index += 1
            else:
                out.append("_")
        else:
            out.append(f"__0{ord(char):02X}")
        index += 1
    return "".join(out)


# --- ports --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Port:
    name: str        # Verilog name
    width: int
    is_input: bool

    @property
    def cname(self):
        return verilator_name(self.name)

    @property
    def words(self):
        return (self.width + 31) // 32


_PORT_DECL = re.compile(r"^\s*(input|output)\s+(?:wire\s+|reg\s+)?(?:signed\s+)?(?:\[(\d+):(\d+)\]\s*)?"
                        r"([A-Za-z_][A-Za-z0-9_$]*)\s*;", re.MULTILINE)


def _verilog_ports(text):
    """Ports of the ``top`` module in Amaranth's Verilog output (submodules are separate modules)."""
    match = re.search(r"^module top\s*\((.*?)^endmodule", text, flags=re.MULTILINE | re.DOTALL)
    if match is None:
        raise ValueError("no module 'top' in the Verilog text")
    ports = []
    for direction, msb, lsb, name in _PORT_DECL.findall(match.group(1)):
        width = 1 if msb == "" else abs(int(msb) - int(lsb)) + 1
        ports.append(_Port(name, width, direction == "input"))
    return ports


def _ctype_get(port, words_var):
    """C++ statements copying port -> uint32 words."""
    c = f"top->{port.cname}"
    if port.width > 64:
        return "".join(f"{words_var}[{k}] = {c}[{k}]; " for k in range(port.words))
    if port.width > 32:
        return f"{words_var}[0] = (uint32_t){c}; {words_var}[1] = (uint32_t)((uint64_t){c} >> 32); "
    return f"{words_var}[0] = (uint32_t){c}; "


def _ctype_set(port, words_var):
    c = f"top->{port.cname}"
    if port.width > 64:
        return "".join(f"{c}[{k}] = {words_var}[{k}]; " for k in range(port.words))
    if port.width > 32:
        return f"{c} = (uint64_t){words_var}[0] | ((uint64_t){words_var}[1] << 32); "
    return f"{c} = {words_var}[0]; "


_HARNESS = r"""// Generated by sim/verilator.py: drives stream {in_stream} / {out_stream} like sim.testbench.run_stream.
#include "Vtop.h"
#include "verilated.h"
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

static const int IN_WORDS = {in_words};
static const int OUT_WORDS = {out_words};

static void parse_hex(const char* s, uint32_t* w, int nwords) {{
    for (int k = 0; k < nwords; k++) w[k] = 0;
    int len = (int)strlen(s), bit = 0;
    for (int p = len - 1; p >= 0; p--, bit += 4) {{
        char c = s[p];
        uint32_t v = (c >= '0' && c <= '9') ? c - '0' : (c >= 'a' && c <= 'f') ? c - 'a' + 10 : c - 'A' + 10;
        if (bit / 32 < nwords) w[bit / 32] |= v << (bit % 32);
    }}
}}

static void print_hex(FILE* f, const uint32_t* w, int nwords) {{
    bool lead = true;
    for (int k = nwords - 1; k >= 0; k--) {{
        if (lead && w[k] == 0 && k > 0) continue;
        fprintf(f, lead ? "%x" : "%08x", w[k]);
        lead = false;
    }}
}}

int main(int argc, char** argv) {{
    if (argc != 3) {{ fprintf(stderr, "usage: %s STIMULUS OUTPUT\n", argv[0]); return 2; }}
    FILE* in = fopen(argv[1], "r");
    FILE* out = fopen(argv[2], "w");
    if (!in || !out) {{ fprintf(stderr, "cannot open files\n"); return 2; }}
    long n_in, n_out, max_cycles; int record, n_static;
    if (fscanf(in, "%ld %ld %ld %d %d", &n_in, &n_out, &max_cycles, &record, &n_static) != 5) return 2;
    VerilatedContext* context = new VerilatedContext;
    Vtop* top = new Vtop{{context}};
    static char buf[1 << 16];
    uint32_t w[1024];
    for (int s = 0; s < n_static; s++) {{
        int index; if (fscanf(in, "%d %65535s", &index, buf) != 2) return 2;
        parse_hex(buf, w, 1024);
        switch (index) {{
{static_cases}
        default: return 2;
        }}
    }}
    std::string valid_coin, ready_coin;
    valid_coin.resize(max_cycles); ready_coin.resize(max_cycles);
    if (fscanf(in, "%s", &valid_coin[0]) != 1) return 2;
    if (fscanf(in, "%s", &ready_coin[0]) != 1) return 2;
    std::vector<uint32_t> inputs((size_t)n_in * (IN_WORDS ? IN_WORDS : 1));
    for (long k = 0; k < n_in; k++) {{
        if (fscanf(in, "%65535s", buf) != 1) return 2;
        if (IN_WORDS) parse_hex(buf, &inputs[(size_t)k * IN_WORDS], IN_WORDS);
    }}
    fclose(in);

    top->clk = 0;
{reset_low}
    top->eval();
    long sent = 0, received = 0, cycle = 0;
    bool offering = false;
    uint32_t in_words[IN_WORDS ? IN_WORDS : 1] = {{0}};
    uint32_t out_words[OUT_WORDS ? OUT_WORDS : 1] = {{0}};
    while (received < n_out || sent < n_in) {{
        if (cycle >= max_cycles) {{
            fprintf(out, "G %ld %ld %ld\n", cycle, sent, received);
            fclose(out);
            return 3;
        }}
        if (!offering && sent < n_in && valid_coin[cycle] == '1') {{
            offering = true;
            if (IN_WORDS) {{ memcpy(in_words, &inputs[(size_t)sent * IN_WORDS], sizeof(in_words));
{set_in_payload} }}
        }}
        int ready = ready_coin[cycle] == '1';
{set_in_valid}
{set_out_ready}
        top->eval();
        int in_ready = {get_in_ready};
        int out_valid = {get_out_valid};
{get_out_payload}
        if (record) {{
            fprintf(out, "T %ld %d ", cycle, (int)offering);
            if (offering && IN_WORDS) print_hex(out, in_words, IN_WORDS); else fputc('0', out);
            fprintf(out, " %d %d %d ", in_ready, out_valid, ready);
            print_hex(out, out_words, OUT_WORDS ? OUT_WORDS : 1);
            fputc('\n', out);
        }}
        if (offering && in_ready) {{ fprintf(out, "I %ld\n", cycle); sent++; offering = false; }}
        if (out_valid && ready) {{
            fprintf(out, "O %ld ", cycle); print_hex(out, out_words, OUT_WORDS ? OUT_WORDS : 1);
            fputc('\n', out); received++;
        }}
        top->clk = 1; top->eval();
        top->clk = 0; top->eval();
        cycle++;
    }}
    fprintf(out, "C %ld\n", cycle);
    fclose(out);
    top->final();
    delete top;
    delete context;
    return 0;
}}
"""


def _stream_ports(ports, stream):
    by_name = {p.name: p for p in ports}
    return (by_name.get(f"{stream}__valid"), by_name.get(f"{stream}__ready"),
            by_name.get(f"{stream}__payload"))


def _harness(ports, in_stream, out_stream):
    i_valid, i_ready, i_payload = _stream_ports(ports, in_stream)
    o_valid, o_ready, o_payload = _stream_ports(ports, out_stream)
    if i_valid is None and i_ready is None:
        raise ValueError(f"the design has no input stream {in_stream!r} "
                         f"(ports: {', '.join(p.name for p in ports)})")
    if o_valid is None and o_ready is None:
        raise ValueError(f"the design has no output stream {out_stream!r} "
                         f"(ports: {', '.join(p.name for p in ports)})")
    stream_names = {p.name for p in (i_valid, i_ready, i_payload, o_valid, o_ready, o_payload) if p}
    static = [p for p in ports if p.is_input and p.name not in stream_names | {"clk", "rst"}]
    cases = "\n".join(f"        case {k}: {_ctype_set(p, 'w')}break;" for k, p in enumerate(static))
    names = {p.name for p in ports}
    text = _HARNESS.format(
        in_stream=in_stream, out_stream=out_stream,
        in_words=i_payload.words if i_payload else 0,
        out_words=o_payload.words if o_payload else 0,
        static_cases=cases,
        reset_low="    top->rst = 0;" if "rst" in names else "",
        set_in_payload=("            " + _ctype_set(i_payload, "in_words")) if i_payload else "",
        set_in_valid=f"        top->{i_valid.cname} = offering;" if i_valid else "",
        set_out_ready=f"        top->{o_ready.cname} = ready;" if o_ready else "",
        get_in_ready=f"top->{i_ready.cname}" if i_ready else "1",
        get_out_valid=f"top->{o_valid.cname}" if o_valid else "1",
        get_out_payload=("        " + _ctype_get(o_payload, "out_words")) if o_payload else "",
    )
    return text, static


# --- build --------------------------------------------------------------------------------------------

@dataclass
class VerilatorModel:
    """A compiled Verilator model of one design (see :func:`build_verilator`)."""

    executable: Path
    directory: Path
    ports: list
    static_ports: list
    in_stream: str
    out_stream: str
    build_seconds: float = 0.0
    cached: bool = False


def emit_top_verilog(component):
    """The Verilog of ``component`` as module ``top``: the text :func:`robocordic.gen.emit.emit_verilog` emits
    (the same ports, no source attributes)."""
    return verilog_backend.convert(component, name="top", ports=ports_of(component), emit_src=False)


_FLAGS = ("--cc", "--exe", "--build", "-Wno-fatal", "-Wno-WIDTH", "--x-assign", "0", "--x-initial", "0",
          "--top-module", "top")


def build_verilator(component, *, in_stream="i", out_stream="o", name=None, build_root=None,
                    jobs=None, verilog=None, harness=None):
    """Emit ``component`` as Verilog and compile it with a stream harness (cached).

    Parameters
    ----------
    component : amaranth.lib.wiring.Component
        Has an input stream ``in_stream`` and an output stream ``out_stream``; other input ports are
        static (set once per run), other outputs are ignored.
    name : str, optional
        Cache directory prefix (default: the component's class name, lower case).
    build_root : str or Path, optional
        Default :data:`DEFAULT_BUILD_ROOT` (``build/verilator``).
    jobs : int, optional
        Parallel compile jobs (default 1: the machine is shared).
    verilog : str, optional
        Verilog text to use instead of emitting it (must define module ``top``).
    harness : str, optional
        C++ ``main`` to compile with the model instead of the stream harness (it then has no
        static ports; :mod:`robocordic.sim.host_sim` bridges a design's serial lines to a socket).

    Returns
    -------
    VerilatorModel
    """
    require_verilator()
    if verilog is None:
        verilog = emit_top_verilog(component)
    ports = _verilog_ports(verilog)
    if harness is None:
        harness, static = _harness(ports, in_stream, out_stream)
    else:
        static = []
    name = name or type(component).__name__.lower()
    if not re.fullmatch(r"[A-Za-z0-9_.\-]+", name):
        raise ValueError(f"name must match [A-Za-z0-9_.-]+, not {name!r}")
    digest = hashlib.sha1("\0".join([verilog, harness, verilator_version() or "", " ".join(_FLAGS)])
                          .encode()).hexdigest()[:16]
    if build_root is None:
        root = DEFAULT_BUILD_ROOT
        root.mkdir(parents=True, exist_ok=True)
    else:
        root = Path(build_root)
    final = root / f"{name}-{digest}"
    exe = final / "obj" / "Vtop"
    model = VerilatorModel(exe, final, ports, static, in_stream, out_stream)
    if exe.exists():
        model.cached = True
        return model
    root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"{name}-{digest}.tmp-", dir=root))
    (work / "top.v").write_text(verilog)
    (work / "harness.cpp").write_text(harness)
    cmd = [_verilator(), *_FLAGS, "-Mdir", "obj", "-o", "Vtop", "-j", str(jobs or 1),
           "top.v", "harness.cpp"]
    start = time.monotonic()
    proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
    (work / "build.log").write_text(" ".join(cmd) + "\n" + proc.stdout + proc.stderr)
    if proc.returncode != 0 or not (work / "obj" / "Vtop").exists():
        raise RuntimeError(f"verilator build failed (exit {proc.returncode}); log: {work / 'build.log'}\n"
                           + (proc.stdout + proc.stderr)[-3000:])
    model.build_seconds = time.monotonic() - start
    try:
        os.rename(work, final)
    except OSError:   # another process built the same design meanwhile: use theirs
        shutil.rmtree(work, ignore_errors=True)
    return model


# --- run ----------------------------------------------------------------------------------------------

def _decode(shape, raw):
    """Raw bits -> the Python value ``run_stream`` reports for a payload of ``shape``."""
    if isinstance(shape, ShapeCastable):
        return payload_to_python(shape.from_bits(raw))
    shape = Shape.cast(shape)
    if shape.signed and raw >> (shape.width - 1):
        raw -= 1 << shape.width
    return raw


def _static_values(component, static_ports, static):
    """Map ``static`` (port name -> int) onto the harness's static port indices."""
    static = dict(static or {})
    names = [p.name for p in static_ports]
    unknown = set(static) - set(names)
    if unknown:
        raise ValueError(f"static input(s) {sorted(unknown)} are not input ports of the design; "
                         f"static inputs: {names or 'none'}")
    lines = []
    for index, port in enumerate(static_ports):
        value = int(static.get(port.name, 0)) & ((1 << port.width) - 1)
        lines.append(f"{index} {value:x}")
    return lines


def run_verilator(component, inputs, *, in_stream="i", out_stream="o", n_outputs=None,
                  in_valid_prob=1.0, out_ready_prob=1.0, seed=0, max_cycles=None, record=False,
                  static=None, name=None, build_root=None, model=None, latency=None, period=None):
    """Simulate the Verilog of ``component`` with Verilator, stimulus as :func:`robocordic.sim.testbench.run_stream`.

    Parameters are those of :func:`robocordic.sim.testbench.run_stream` (same meaning, same coins for the same
    ``seed``), plus:

    static : dict, optional
        Values (ints, raw bits) of input ports outside the two streams, by Verilog port name
        (``"config__mode"``); default 0.
    name, build_root :
        See :func:`build_verilator`.
    model : VerilatorModel, optional
        A model already built for this component (skips emission and the cache lookup).

    Returns
    -------
    sim.testbench.StreamRun
        ``outputs`` decoded exactly as ``run_stream`` decodes them; ``seconds`` is the simulation time
        (the build is not counted); ``trace`` with ``record=True``.
    """
    n_in = len(inputs)
    n_out = n_in if n_outputs is None else int(n_outputs)
    valid_coin, ready_coin, max_cycles = stream_coins(n_in, n_out, in_valid_prob, out_ready_prob, seed,
                                                      max_cycles, *design_timing(component, latency, period))
    if model is None:
        model = build_verilator(component, in_stream=in_stream, out_stream=out_stream, name=name,
                                build_root=build_root)
    i_port = getattr(component, in_stream)
    o_port = getattr(component, out_stream)
    i_shape = payload_shape(i_port)
    o_shape = payload_shape(o_port)

    static_lines = _static_values(component, model.static_ports, static)
    with tempfile.TemporaryDirectory(prefix="run-", dir=model.directory) as tmp:
        stim = Path(tmp) / "stimulus.txt"
        result_path = Path(tmp) / "result.txt"
        _write_stimulus(stim, inputs, i_shape, n_out, max_cycles, record, static_lines, valid_coin,
                        ready_coin)
        start = time.perf_counter()
        proc = subprocess.run([str(model.executable), str(stim), str(result_path)],
                              capture_output=True, text=True)
        seconds = time.perf_counter() - start
        text = result_path.read_text() if result_path.exists() else ""
    if proc.returncode not in (0, 3):
        raise RuntimeError(f"Verilator model {model.executable} failed (exit {proc.returncode}): "
                           f"{proc.stderr[-2000:]}")
    return _parse_result(text, o_shape, n_in, n_out, seconds)


def _write_stimulus(path, inputs, i_shape, n_out, max_cycles, record, static_lines, valid_coin, ready_coin):
    """The harness's stimulus file: counts, static inputs, the two coin strings, one hex payload a line."""
    with open(path, "w") as f:
        f.write(f"{len(inputs)} {n_out} {max_cycles} {int(bool(record))} {len(static_lines)}\n")
        for line in static_lines:
            f.write(line + "\n")
        f.write("".join("1" if c else "0" for c in valid_coin) + "\n")
        f.write("".join("1" if c else "0" for c in ready_coin) + "\n")
        for value in inputs:
            raw = flatten_payload(i_shape, value) if i_shape is not None else 0
            f.write(f"{raw:x}\n")


def _parse_result(text, o_shape, n_in, n_out, seconds):
    """The :class:`StreamRun` of the harness's result lines (``O`` output, ``I`` input handshake,
    ``T`` trace record, ``C`` cycles; ``G``: it gave up, a ``RuntimeError``)."""
    result = StreamRun(outputs=[], in_cycles=[], out_cycles=[], cycles=0, seconds=seconds)
    for line in text.splitlines():
        kind, *rest = line.split()
        if kind == "O":
            result.out_cycles.append(int(rest[0]))
            result.outputs.append(_decode(o_shape, int(rest[1], 16)) if o_shape is not None else {})
        elif kind == "I":
            result.in_cycles.append(int(rest[0]))
        elif kind == "T":
            cycle, in_valid, in_payload, in_ready, out_valid, out_ready, out_payload = rest
            result.trace.append(CycleRecord(int(cycle), int(in_valid), int(in_payload, 16),
                                            int(in_ready), int(out_valid), int(out_ready),
                                            int(out_payload, 16)))
        elif kind == "C":
            result.cycles = int(rest[0])
        elif kind == "G":
            cycle, sent, received = rest
            raise RuntimeError(f"run_verilator: gave up after {cycle} cycles with {sent}/{n_in} inputs "
                               f"accepted and {received}/{n_out} outputs received")
    return result
