"""The emitted Verilog under a second simulator: cocotb on Icarus Verilog (:mod:`robocordic.sim.icarus`),
driven by the same stimulus as the Amaranth tests (the same valid/ready coins and payloads), against the
bit-exact model and, handshake for handshake, the Amaranth simulation."""

import numpy as np
import pytest

from robocordic.gen.cordic_eval import full_range_codes, model_outputs, stimulus_rows
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.sim.icarus import icarus_available, run_icarus
from robocordic.sim.testbench import simulate_stream

pytestmark = pytest.mark.skipif(not icarus_available(), reason="Icarus Verilog or cocotb not installed")


@pytest.mark.parametrize("config, n", [(CordicConfig(), 60),
                                       (CordicConfig(architecture="serial", mode="vectoring"), 12)],
                         ids=["unrolled", "serial-vectoring"])
def test_pe_on_icarus_equals_the_model_and_the_amaranth_handshakes(config, n, tmp_path):
    xi, yi, zi = full_range_codes(config, n, np.random.default_rng(2), edges_first=True)
    rows = stimulus_rows(xi, yi, zi)
    stimulus = {"in_valid_prob": 0.7, "out_ready_prob": 0.6, "seed": 3}
    run = run_icarus(CordicPE(config), rows, build_dir=tmp_path, **stimulus)
    model = model_outputs(config, xi, yi, zi)
    for name, ref in zip(("x", "y", "z", "invalid"), model):
        assert np.array_equal(run.column(name), np.asarray(ref, dtype=np.int64)), name
    amaranth = simulate_stream(CordicPE(config), rows, **stimulus)
    assert (run.in_cycles, run.out_cycles) == (amaranth.in_cycles, amaranth.out_cycles)
