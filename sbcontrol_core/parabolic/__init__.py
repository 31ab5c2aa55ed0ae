"""Parabolic PDE-ODE systems (thesis Ch. 3, CSL 2024): plant, kernels, controllers."""
from .controller import ParabolicController, SampledTransformation, SolutionBasedController
from .kernel import Kernel, ParabolicKernel
from .linear import LinearBacksteppingController, LinearTransformation, gain_profiles
from .plant import ParabolicPlant
from .reference import GevreyStep
from .system import ParabolicSystem
from .taylor import Signal

__all__ = ["ParabolicSystem", "ParabolicPlant", "ParabolicKernel", "ParabolicController",
           "Kernel", "SolutionBasedController",
           "SampledTransformation", "LinearBacksteppingController", "LinearTransformation",
           "gain_profiles", "GevreyStep", "Signal"]
