"""Actuator placement (docs/TOOLS.md section 6): energy-based modal and spatial
controllability scores for single actuators, pairs and larger sets, placement by
achievable attenuation (least-squares optimum), consistency checks against identified
FRFs, and chunked, parallel evaluation for FE-size candidate sets."""
