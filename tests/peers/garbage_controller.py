"""A controller of the user's, through hilrig, that answers with garbage now and then: every
5th command has a NaN rotor speed, every 7th one out of range. The plant must refuse and count
them, and fly on the others (hover speeds)."""

import math
import sys

import hilrig


class Garbage:
    name = "garbage"

    def __init__(self):
        self.n = 0

    def step(self, t, x, omega):
        self.n += 1
        if self.n % 5 == 0:
            return [math.nan, 212.7, 212.7, 212.7]
        if self.n % 7 == 0:
            return [212.7, -3.0, 212.7, 1e9]
        return [212.718, 212.718, 212.718, 212.718]


sys.exit(hilrig.main(Garbage()))
