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
        """An npz in the export layout, or a universal file of FRFs (type 58): its responses
        are the points, its references the candidates; housings of the demonstration
        gearbox's point names are known, any other point is taken as transverse."""
        if Path(path).suffix.lower() in (".uff", ".unv"):
            frf = FrfSet._load_uff(path)
            return frf.with_points(points) if points is not None else frf
        from avc.inputs import open_npz

        with open_npz(path, "secondary-path FRFs in the export layout (avc plant export, avc frf)") as z:
            freqs = z.array("freqs_hz", ndim=1)
            sec = z.array("secondary", ndim=3, complex_ok=True)
            names = z.names("point_names")
            cand = z.names("candidate_names")
            housing = z.names("point_housing", unique=False) if "point_housing" in z else ["transverse"] * len(names)
            cand_h = (
                z.names("candidate_housing", unique=False) if "candidate_housing" in z else ["transverse"] * len(cand)
            )
            if sec.shape != (freqs.size, len(names), len(cand)):
                raise z.fail(
                    "secondary",
                    f"shape {sec.shape} does not match (freqs_hz, point_names, candidate_names) = "
                    f"({freqs.size}, {len(names)}, {len(cand)})",
                )
            if len(housing) != len(names) or len(cand_h) != len(cand):
                raise z.fail("point_housing", "one housing per point and per candidate")
            for key, values in (("point_housing", housing), ("candidate_housing", cand_h)):
                odd = sorted({h for h in values if h not in ("clutch", "transverse")})
                if odd:
                    raise z.fail(key, f"housings must be 'clutch' or 'transverse', found {', '.join(odd)}")
            if not names or not cand:
                raise z.fail("candidate_names" if names else "point_names", "no entries")
            if not np.any(sec):
                raise z.fail("secondary", "every path is zero")
            if freqs.size < 2 or np.any(np.diff(freqs) <= 0) or freqs[0] < 0:
                raise z.fail("freqs_hz", "expected at least two strictly increasing frequencies from 0 Hz up")
        frf = FrfSet(freqs.astype(float), tuple(names), tuple(housing), tuple(cand), tuple(cand_h), sec)
        return frf.with_points(points) if points is not None else frf

    @staticmethod
    def _load_uff(path: str | Path) -> FrfSet:
        from avc.design.frf import model_housing
        from avc.export import read_frf_uff

        uff = read_frf_uff(path)
        if not np.any(uff.frf):
            raise ValueError(f"{path}: every FRF is zero")
        housing = model_housing(uff.responses + uff.references)
        return FrfSet(
            uff.freqs_hz,
            tuple(uff.responses),
            tuple(housing.get(n, "transverse") for n in uff.responses),
            tuple(uff.references),
            tuple(housing.get(n, "transverse") for n in uff.references),
            uff.frf,
        )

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
        if not lo_hz < hi_hz:
            raise ValueError(f"band {lo_hz:g}-{hi_hz:g} Hz: the lower edge must be below the upper one")
        keep = (self.freqs_hz >= lo_hz) & (self.freqs_hz <= hi_hz)
        if keep.sum() < 2:
            raise ValueError(
                f"band {lo_hz:g}-{hi_hz:g} Hz holds {int(keep.sum())} of the file's frequencies "
                f"({self.freqs_hz[0]:g}-{self.freqs_hz[-1]:g} Hz): at least two are needed"
            )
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
