"""Secondary-path FRFs in the simulator's export layout, with the housing groups."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class FrfSet:
    freqs_hz: np.ndarray  # (N,)
    point_names: tuple[str, ...]  # K mounting points
    point_housing: tuple[str, ...]
    candidate_names: tuple[str, ...]  # I candidates
    candidate_housing: tuple[str, ...]
    secondary: np.ndarray  # (N, K, I) complex

    @staticmethod
    def load(path: str | Path, points: list[str] | None = None) -> FrfSet:
        data = np.load(path)
        for key in ("freqs_hz", "point_names", "candidate_names", "secondary"):
            if key not in data:
                raise ValueError(f"{path}: missing key {key!r} (the simulator's export layout)")
        names = [str(p) for p in data["point_names"]]
        housing = [str(h) for h in data["point_housing"]] if "point_housing" in data else ["transverse"] * len(names)
        cand = [str(c) for c in data["candidate_names"]]
        cand_h = (
            [str(h) for h in data["candidate_housing"]] if "candidate_housing" in data else ["transverse"] * len(cand)
        )
        frf = FrfSet(
            np.asarray(data["freqs_hz"], float),
            tuple(names),
            tuple(housing),
            tuple(cand),
            tuple(cand_h),
            np.asarray(data["secondary"]),
        )
        return frf.with_points(points) if points is not None else frf

    def with_points(self, points: list[str]) -> FrfSet:
        missing = [p for p in points if p not in self.point_names]
        if missing:
            raise ValueError(f"points {missing} are not in the FRF file ({', '.join(self.point_names)})")
        idx = [self.point_names.index(p) for p in points]
        return replace(
            self,
            point_names=tuple(points),
            point_housing=tuple(self.point_housing[i] for i in idx),
            secondary=self.secondary[:, idx, :],
        )

    def band(self, lo_hz: float, hi_hz: float) -> FrfSet:
        keep = (self.freqs_hz >= lo_hz) & (self.freqs_hz <= hi_hz)
        if not keep.any():
            raise ValueError(f"no frequencies in {lo_hz}-{hi_hz} Hz")
        return replace(self, freqs_hz=self.freqs_hz[keep], secondary=self.secondary[keep])

    def at(self, freqs_hz: np.ndarray) -> np.ndarray:
        """Linear interpolation of the paths at given frequencies, (F, K, I)."""
        f = np.asarray(freqs_hz, dtype=float)
        out = np.empty((f.size,) + self.secondary.shape[1:], dtype=complex)
        flat = self.secondary.reshape(self.freqs_hz.size, -1)
        for j in range(flat.shape[1]):
            out.reshape(f.size, -1)[:, j] = np.interp(f, self.freqs_hz, flat[:, j].real) + 1j * np.interp(
                f, self.freqs_hz, flat[:, j].imag
            )
        return out
