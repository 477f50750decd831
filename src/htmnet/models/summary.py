"""Parameter count of every HTMNet variant, in millions, as a markdown table.

``python -m htmnet.models.summary`` builds each fusion variant of :data:`~htmnet.models.variants.VARIANTS`
(none; bottleneck and layerwise, each with 2/4/6 blocks) with each decoder (msfm, plain) at the
paper's 240x320 (the Swin's window sizes, and so its relative-position tables, depend on the size
it is built for) and counts the parameters of the whole network and of its encoder, fusion and
decoder. The paper's figures stand beside the two variants it reports (Tab. "fusion methods").
Plain code: no config composition, no training layer. The networks are built on the meta device:
a parameter count needs the shapes only, and the weight initialisation (seconds per network on a
CPU) is skipped.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, replace

import torch

from htmnet.models.parameters import count_parameters
from htmnet.models.variants import DECODERS, PAPER_IMAGE_SIZE, VARIANTS, Variant


@dataclass(frozen=True)
class VariantCount:
    variant: Variant
    encoder_params: int
    fusion_params: int
    decoder_params: int

    @property
    def total_params(self) -> int:
        return self.encoder_params + self.fusion_params + self.decoder_params


def summary_variants() -> list[Variant]:
    """Every HTMNet fusion variant of the registry with each decoder (the paper's size only on its own decoder)."""
    fusions = [v for v in VARIANTS.values() if v.model == "htmnet" and v.decoder == "msfm"]
    return [variant if decoder == variant.decoder else replace(variant, decoder=decoder, paper_params_m=None)
            for variant in fusions for decoder in DECODERS]


def count_variants(image_size: tuple[int, int] = PAPER_IMAGE_SIZE) -> list[VariantCount]:
    """Build each variant of :func:`summary_variants` (shapes only) and count its parameters."""
    counts = []
    for variant in summary_variants():
        with torch.device("meta"):
            net = variant.build(image_size)
        counts.append(VariantCount(variant, count_parameters(net.encoder), count_parameters(net.fusion),
                                   count_parameters(net.decoder)))
    return counts


def markdown_table(counts: list[VariantCount]) -> str:
    header = (
        "| fusion | BFM depth | decoder | encoder (M) | fusion (M) | decoder (M) | total (M) | paper (M) |\n"
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |"
    )
    rows = []
    for c in counts:
        v = c.variant
        rows.append(
            f"| {v.fusion} | {v.num_blocks if v.num_blocks else '-'} | {v.decoder} "
            f"| {c.encoder_params / 1e6:.3f} | {c.fusion_params / 1e6:.3f} | {c.decoder_params / 1e6:.3f} "
            f"| {c.total_params / 1e6:.3f} | {v.paper_params_m if v.paper_params_m is not None else '-'} |"
        )
    return "\n".join([header, *rows])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image-size", type=int, nargs=2, default=PAPER_IMAGE_SIZE, metavar=("H", "W"),
                        help="the size the Swin is built for (data.image_size; default 240 320)")
    args = parser.parse_args(argv)
    print(markdown_table(count_variants(tuple(args.image_size))))


if __name__ == "__main__":
    main()
