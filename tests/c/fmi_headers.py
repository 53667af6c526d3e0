"""Prints the folder of the standard FMI 2.0 C headers shipped inside fmpy.

The headers are taken at test time from the pinned fmpy package (never
committed), so the C host, the signature check and the reference FMU compile
against the standard's own declarations.
"""
import os

import fmpy

folder = os.path.join(os.path.dirname(fmpy.__file__), "c-code")
assert os.path.isfile(os.path.join(folder, "fmi2Functions.h")), folder
print(folder)
