"""Parameter count of every HTMNet variant, in millions, as a markdown table.

``python -m htmnet.models.summary`` composes the run config (conf/train.yaml) with Hydra for each
fusion (none; bottleneck and layerwise, each with bfm.depth 2/4/6) and decoder (msfm, plain) at
``data.image_size`` = the paper's 240x320 (the Swin's window sizes, and so its relative-position
tables, depend on the size it is built for), instantiates ``model`` and counts the parameters of
the whole network and of its encoder, fusion and decoder. The paper's figures stand beside the two
variants it reports (Tab. "fusion methods").
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from htmnet.train.module import count_parameters

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
FUSIONS = (("none", None), *((fusion, depth) for fusion in ("bottleneck", "layerwise") for depth in (2, 4, 6)))
DECODERS = ("msfm", "plain")
PAPER_MILLIONS = {("bottleneck", 4, "msfm"): 11.31, ("layerwise", 4, "msfm"): 8.57}


@dataclass(frozen=True)
class VariantCount:
    fusion: str
    bfm_depth: int | None
    decoder: str
    encoder_params: int
    fusion_params: int
    decoder_params: int

    @property
    def total_params(self) -> int:
        return self.encoder_params + self.fusion_params + self.decoder_params


def count_variants(conf_dir: Path = CONF_DIR, image_size: tuple[int, int] = (240, 320)) -> list[VariantCount]:
    """Build each fusion x decoder variant from the Hydra configs and count its parameters."""
    if not (conf_dir / "train.yaml").is_file():
        raise FileNotFoundError(f"no train.yaml in {conf_dir}: run from a checkout of the repository (conf/ beside src/)")
    counts = []
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        for fusion, depth in FUSIONS:
            for decoder in DECODERS:
                overrides = [f"fusion={fusion}", f"decoder={decoder}", f"data.image_size=[{image_size[0]},{image_size[1]}]"]
                if depth is not None:
                    overrides.append(f"bfm.depth={depth}")
                model = instantiate(compose(config_name="train", overrides=overrides).model)
                counts.append(
                    VariantCount(
                        fusion,
                        depth,
                        decoder,
                        count_parameters(model.encoder),
                        count_parameters(model.fusion),
                        count_parameters(model.decoder),
                    )
                )
    return counts


def markdown_table(counts: list[VariantCount]) -> str:
    header = (
        "| fusion | BFM depth | decoder | encoder (M) | fusion (M) | decoder (M) | total (M) | paper (M) |\n"
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |"
    )
    rows = []
    for c in counts:
        paper = PAPER_MILLIONS.get((c.fusion, c.bfm_depth, c.decoder))
        rows.append(
            f"| {c.fusion} | {c.bfm_depth if c.bfm_depth is not None else '-'} | {c.decoder} "
            f"| {c.encoder_params / 1e6:.3f} | {c.fusion_params / 1e6:.3f} | {c.decoder_params / 1e6:.3f} "
            f"| {c.total_params / 1e6:.3f} | {paper if paper is not None else '-'} |"
        )
    return "\n".join([header, *rows])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conf-dir", type=Path, default=CONF_DIR, help="Hydra config folder (default: the repo's conf/)")
    parser.add_argument("--image-size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"), help="data.image_size")
    args = parser.parse_args(argv)
    print(markdown_table(count_variants(args.conf_dir, tuple(args.image_size))))


if __name__ == "__main__":
    main()
