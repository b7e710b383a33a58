"""robocordic: CORDIC hardware for robotic computations (Lee & Chang), in Amaranth HDL.

The names here are what a user instantiates or calls; the layers behind them are
:mod:`robocordic.hdl` (Amaranth components), :mod:`robocordic.sim` (float golden and bit-exact integer
models, testbenches) and :mod:`robocordic.gen` (robots, task graphs, scheduling, programs, emission, the
``robocordic`` command).

Components
    :class:`CordicConfig`, :class:`CordicPE`, :class:`FixedFormat`, :class:`DelayLine`,
    :class:`TappedDelayLine`, :class:`CreditFifo`, :class:`IKPipeline`, :class:`SimdArray`,
    :class:`SimdDynamics`
Plans, programs, robots
    :func:`build_ik_plan` (the IK pipeline's plan from a robot), :func:`dynamics_program`,
    :func:`recurrence_program`, :class:`Robot`, :func:`load_robot`
Golden models (float64)
    :func:`cordic_golden`, :func:`fkine`, :func:`ikine_puma`, :func:`ne_base`
Bit-exact models (integers, equal to the hardware bit for bit)
    :func:`cordic_model`, :func:`pipeline_model` with :func:`encode_poses` / :func:`decode_angles`,
    :func:`simd_model`

On a board
    :mod:`robocordic.host`: ``connect(port)`` and the designs' calls over the serial host link

Each name is imported on first use, so ``import robocordic`` (and the command line) stays fast.
"""

import importlib

# public name -> (module, name in that module)
_PUBLIC = {
    "CordicConfig": ("robocordic.hdl.cordic_config", "CordicConfig"),
    "CordicPE": ("robocordic.hdl.cordic", "CordicPE"),
    "FixedFormat": ("robocordic.hdl.fixed", "FixedFormat"),
    "DelayLine": ("robocordic.hdl.delay", "DelayLine"),
    "TappedDelayLine": ("robocordic.hdl.delay", "TappedDelayLine"),
    "CreditFifo": ("robocordic.hdl.credit", "CreditFifo"),
    "IKPipeline": ("robocordic.hdl.pipeline", "IKPipeline"),
    "SimdArray": ("robocordic.hdl.simd", "SimdArray"),
    "SimdDynamics": ("robocordic.hdl.simd_dynamics", "SimdDynamics"),
    "build_ik_plan": ("robocordic.gen.ik_plan", "build_ik_plan"),
    "dynamics_program": ("robocordic.gen.program", "dynamics_program"),
    "recurrence_program": ("robocordic.gen.program", "recurrence_program"),
    "Robot": ("robocordic.gen.robot", "Robot"),
    "load_robot": ("robocordic.gen.robot", "load_robot"),
    "cordic_golden": ("robocordic.sim.golden.cordic", "cordic_golden"),
    "fkine": ("robocordic.sim.golden.kinematics", "fkine"),
    "ikine_puma": ("robocordic.sim.golden.kinematics", "ikine_puma"),
    "ne_base": ("robocordic.sim.golden.dynamics", "ne_base"),
    "cordic_model": ("robocordic.sim.bitexact.cordic", "cordic_model"),
    "pipeline_model": ("robocordic.sim.bitexact.pipeline", "pipeline_model"),
    "encode_poses": ("robocordic.sim.bitexact.pipeline", "encode_poses"),
    "decode_angles": ("robocordic.sim.bitexact.pipeline", "decode_angles"),
    "simd_model": ("robocordic.sim.bitexact.simd", "run"),
}

__all__ = list(_PUBLIC)


def __getattr__(name):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'robocordic' has no attribute {name!r}")
    module, attr = _PUBLIC[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
