"""FMPy (independent of the rig) steps an FMU open loop, as tests/fmu.rs compares with
`hil sim --fmu ... --controller none`:

    fmpy_open_loop.py MODEL.fmu STEP_S STOP_S INPUTS.csv|- OUT.csv [NAME=VALUE ...]

Co-Simulation at a fixed communication step; the inputs from the CSV (a `t` column and one per
input, linear between rows, as FMPy reads it); the outputs of every step written as CSV with
`repr` floats (round-trip exact)."""

import sys

import numpy as np
from fmpy import read_model_description, simulate_fmu


def main():
    fmu, step, stop, inputs, out = sys.argv[1:6]
    step, stop = float(step), float(stop)
    start_values = {}
    for arg in sys.argv[6:]:
        name, value = arg.split("=", 1)
        start_values[name] = float(value)
    md = read_model_description(fmu)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    signals = None
    if inputs != "-":
        table = np.genfromtxt(inputs, delimiter=",", names=True)
        signals = np.array(
            [tuple(row) for row in table],
            dtype=[("time", np.float64)] + [(n, np.float64) for n in table.dtype.names[1:]],
        )
    result = simulate_fmu(
        fmu,
        fmi_type="CoSimulation",
        stop_time=stop,
        step_size=step,
        output_interval=step,
        start_values=start_values,
        input=signals,
        output=outputs,
    )
    with open(out, "w") as f:
        f.write(",".join(["t"] + outputs) + "\n")
        for row in result:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


if __name__ == "__main__":
    main()
