"""Lock-step population training: many learners (DRACO2, stock SB3, scripted, frozen) in the same auction games."""

from sb3_draco.population.scenarios import SCENARIOS, get_scenario, homogeneous_population, mixed_population
from sb3_draco.population.spec import LearnerSpec, PopulationSpec, load_population, population_from_dict

__all__ = [
    "SCENARIOS",
    "LearnerSpec",
    "PopulationSpec",
    "get_scenario",
    "homogeneous_population",
    "load_population",
    "mixed_population",
    "population_from_dict",
]
