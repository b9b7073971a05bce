"""A controller of any model (hilrig.main_model) that answers every sample with each input at
HIL_CONSTANT (default 0.1): the smallest peer a model's run can have, for tests/fmu.rs."""

import os

import hilrig


class Constant:
    name = "constant"

    def __init__(self, value: float, inputs: int):
        self.answer = [value] * inputs

    def step(self, t, y):
        return self.answer


if __name__ == "__main__":
    inputs = [n for n in os.environ.get("HIL_MODEL_INPUTS", "").split(",") if n.strip()]
    value = float(os.environ.get("HIL_CONSTANT", "0.1"))
    raise SystemExit(hilrig.main_model(Constant(value, len(inputs))))
