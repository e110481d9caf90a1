"""gantryctl: modelling and control of flexible gantry cranes.

SI units throughout. Axes follow the thesis: x along the top beam (trolley travel),
y vertical up, z lateral; gravity acts along -y. Node DOFs are ordered
ux, uy, uz, rx, ry, rz.

The public API (imported on first use, so ``import gantryctl`` stays cheap):

========================  ==================================================================
models and parameters     :func:`load_model`, :func:`load_crane_params`, :class:`CraneParams`,
                          :class:`Drive`, :class:`Initial`, :class:`Frame`
frame analysis            :func:`assemble`, :func:`modal_analysis`, :func:`static_solve`
linear plants             :func:`linear_plant`, :func:`linearize_at`, :func:`static_equilibrium`
                          (the operating point, with the trim force), :func:`plant_family`,
                          :class:`PlantFamily`, :func:`modal_summary`, :func:`pole_migration`
reduced plant             :func:`modal_basis`, :class:`ReducedPlant`
simulators                :class:`RigidCrane`, :class:`ReducedCrane`, :class:`FECrane`
                          (``run(initial, t_end, inputs=... | controller=...)``)
results and metrics       :class:`SimulationResult`, :func:`transfer_metrics`,
                          :func:`dominant_frequencies`, :func:`format_metrics_table`
scenarios (load cases)    :func:`load_scenario`, :func:`run_scenario`, :func:`load_study`,
                          :func:`run_study`
controllers               the :mod:`gantryctl.controllers` package (shapers, PID, fuzzy, LQR/LQG,
                          MPC, time-optimal, C export); design files via :mod:`gantryctl.design`
========================  ==================================================================
"""

from importlib import import_module

from .errors import GantryError

__version__ = "0.2.0"

_API = {
    "load_model": "io", "load_crane_params": "io", "CraneParams": "params", "Drive": "params",
    "Initial": "params", "Frame": "params", "assemble": "fe.assemble", "modal_analysis": "fe.assemble",
    "static_solve": "fe.assemble", "linear_plant": "linearize", "linearize_at": "linearize",
    "static_equilibrium": "linearize", "plant_family": "linearize", "PlantFamily": "linearize",
    "modal_summary": "linearize", "pole_migration": "linearize",
    "modal_basis": "basis", "ReducedPlant": "reduce", "RigidCrane": "simulators", "ReducedCrane": "simulators",
    "FECrane": "simulators", "SimulationResult": "result", "transfer_metrics": "analysis",
    "dominant_frequencies": "analysis", "format_metrics_table": "analysis", "load_study": "studies",
    "run_study": "studies",
    "load_scenario": "simulate", "run_scenario": "simulate",
}

__all__ = ["GantryError", "__version__", *_API]

# no public name may equal a submodule's: importing the submodule would rebind it
# (gantryctl.linearize is the module; the function at s is linearize.linearize)


def __getattr__(name):
    mod = _API.get(name)
    if mod is None:
        raise AttributeError(f"module 'gantryctl' has no attribute {name!r}")
    value = getattr(import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
