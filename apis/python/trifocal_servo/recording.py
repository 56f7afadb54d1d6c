"""A recording to play: what ``trifocal-servo run --record-images --out DIR`` writes in
``DIR/recording/`` (common/pipeline/src/recording.rs): ``frames.csv`` (``file,time_s`` and,
in a simulation, ``x_m,y_m,phi_deg``; ``#`` comments), the frames as 8-bit PNG, and
``teach/target.png``, the teach image. A folder of ``*.png`` without ``frames.csv`` is its
images in name order."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

FRAMES_FILE = "frames.csv"
TEACH_IMAGE = Path("teach") / "target.png"


@dataclass(frozen=True)
class Recording:
    folder: Path
    frames: list[Path]  # the images, in playing order
    teach_image: Path | None  # teach/target.png, when the folder has one

    @classmethod
    def open(cls, folder: Path | str) -> "Recording":
        folder = Path(folder)
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder} is not a folder of images (a recording)")
        listing = folder / FRAMES_FILE
        if listing.is_file():
            frames = []
            lines = listing.read_text().splitlines()
            for n, line in enumerate(lines, 1):
                line = line.strip()
                if not line or line.startswith("#") or line.startswith("file,"):
                    continue
                path = folder / line.split(",")[0].strip()
                if not path.is_file():
                    raise FileNotFoundError(f"{listing}, line {n}: {path} does not exist")
                frames.append(path)
        else:
            frames = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".png")
        if not frames:
            raise ValueError(f"{folder}: no frames (neither {FRAMES_FILE} nor *.png images)")
        teach = folder / TEACH_IMAGE
        return cls(folder, frames, teach if teach.is_file() else None)
