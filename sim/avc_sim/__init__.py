"""Gearbox simulator: modal housing, gear-mesh excitation, inertial-mass actuators, MFC
sensor chain and the firmware itself in the loop through word-level virtual chips."""

from .model import DEFAULT_MODEL, ModalModel, ModelError, load_model

__all__ = ["DEFAULT_MODEL", "ModalModel", "ModelError", "load_model"]
