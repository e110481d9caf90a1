"""Finite elements of the crane framework: the beam element, assembly and analyses, builders."""
