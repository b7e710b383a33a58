"""robocordic: CORDIC hardware for robotic computations (Lee & Chang), in Amaranth HDL.

The names here are what a user instantiates or calls; the layers behind them are
:mod:`robocordic.hdl` (Amaranth components), :mod:`robocordic.sim` (float golden and bit-exact integer
models, testbenches) and :mod:`robocordic.gen` (robots, task graphs, scheduling, programs, emission, the
``robocordic`` command).
"""

from .hdl.cordic_config import CordicConfig
from .hdl.cordic import CordicPE
from .hdl.fixed import FixedFormat
from .hdl.delay import DelayLine, TappedDelayLine
from .hdl.credit import CreditFifo
from .hdl.pipeline import IKPipeline
from .hdl.simd import SimdArray
from .hdl.simd_dynamics import SimdDynamics
from .sim.golden.cordic import cordic_golden
from .sim.golden.kinematics import fkine, ikine_puma
from .sim.golden.dynamics import ne_base
from .sim.bitexact.cordic import cordic_model
from .sim.bitexact.pipeline import pipeline_model, encode_poses, decode_angles
from .sim.bitexact.simd import run as simd_model
from .gen.robot import Robot, load_robot
from .gen.ik_formats import build_ik_plan
from .gen.program import dynamics_program, recurrence_program

__all__ = [
    # components
    "CordicConfig", "CordicPE", "FixedFormat", "DelayLine", "TappedDelayLine", "CreditFifo",
    "IKPipeline", "SimdArray", "SimdDynamics",
    # plans, programs, robots
    "build_ik_plan", "dynamics_program", "recurrence_program", "Robot", "load_robot",
    # golden (float64) models
    "cordic_golden", "fkine", "ikine_puma", "ne_base",
    # bit-exact (integer) models
    "cordic_model", "pipeline_model", "encode_poses", "decode_angles", "simd_model",
]
