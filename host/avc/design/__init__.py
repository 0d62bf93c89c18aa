"""Engineering tools of the design chain (docs/TOOLS.md): sensor conditioning, FRF and
transmissibility estimation, MFC calibration, modal damping update, force requirement."""
