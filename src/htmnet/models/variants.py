"""The networks the paper's tables report, each named once.

A :class:`Variant` says which network a table row is: the model (HTMNet or a parameter-free
baseline), HTMNet's fusion and its number of Transformer-Mamba blocks, and the decoder, in the
words of the config groups (``model=``, ``fusion=``, ``bfm.depth=``, ``decoder=``). :data:`VARIANTS`
holds them by the short names the sweeps' table rows use (``variant:`` in ``sweeps/*.yaml``); the
parameter summary (:mod:`htmnet.models.summary`) and the tests read them from here.

:meth:`Variant.build` constructs the network in plain code, with every other setting at the
value the configs give it (``conf/encoder/dual_branch.yaml``, ``conf/decoder/*.yaml``, the
``bfm`` node). :meth:`Variant.config_choices` says the same in config words: every sweep job is
checked against it as it starts (:func:`htmnet.sweeps.layout.check_job_network`), so a row file and
its variant cannot drift apart.
"""
from __future__ import annotations

from dataclasses import dataclass

from torch import nn

from htmnet.core.errors import UserInputError
from htmnet.models.baselines import InpaintBaseline, RawDepthBaseline
from htmnet.models.decoder import FusionDecoder
from htmnet.models.encoder import DualBranchEncoder
from htmnet.models.fusion import AdditionFusion, BottleneckFusion, LayerwiseFusion
from htmnet.models.htmnet import HTMNet

BASELINES = {"raw_depth": RawDepthBaseline, "inpaint": InpaintBaseline}
FUSIONS = {"none": AdditionFusion, "bottleneck": BottleneckFusion, "layerwise": LayerwiseFusion}
DECODERS = ("msfm", "plain")  # decoder=msfm: the MSFM cascade; decoder=plain: "w/o MSFM"
PAPER_IMAGE_SIZE = (240, 320)


@dataclass(frozen=True)
class Variant:
    """One network of the paper's tables.

    Args:
        name: how the paper's tables name it.
        fusion: ``none``, ``bottleneck`` or ``layerwise`` (``fusion=``); HTMNet only.
        num_blocks: Transformer-Mamba blocks in the network (``bfm.depth``); 0 without fusion blocks.
        model: ``htmnet`` or a baseline (``raw_depth``, ``inpaint``): the ``model=`` option.
        decoder: ``msfm`` or ``plain`` (``decoder=``); HTMNet only.
        paper_params_m: the size the paper reports for it, in millions (None: not reported).
    """

    name: str
    fusion: str
    num_blocks: int
    model: str = "htmnet"
    decoder: str = "msfm"
    paper_params_m: float | None = None

    def __post_init__(self) -> None:
        if self.model != "htmnet" and self.model not in BASELINES:
            raise UserInputError(
                f"Variant {self.name!r}: model must be htmnet or one of {sorted(BASELINES)}, got {self.model!r}"
            )
        if self.fusion not in FUSIONS or self.decoder not in DECODERS:
            raise UserInputError(f"Variant {self.name!r}: fusion must be one of {sorted(FUSIONS)} and decoder one of "
                                 f"{list(DECODERS)}, got {self.fusion!r} and {self.decoder!r}")
        if (self.num_blocks == 0) != (self.fusion == "none"):
            raise UserInputError(f"Variant {self.name!r}: fusion={self.fusion} with {self.num_blocks} blocks; "
                                 "fusion=none has 0 blocks, the other fusions at least 1")

    def config_choices(self) -> dict[str, tuple[object, ...]]:
        """What a job's config must choose to build this network: config group or key -> the values
        that do (HTMNet alone, ``model=htmnet``, or inside the default job's ``model=sensor_merge``)."""
        if self.model in BASELINES:
            return {"model": (self.model,)}
        choices: dict[str, tuple[object, ...]] = {"model": ("htmnet", "sensor_merge"), "fusion": (self.fusion,),
                                                  "decoder": (self.decoder,)}
        return choices if self.fusion == "none" else {**choices, "bfm.depth": (self.num_blocks,)}

    def build(self, image_size: tuple[int, int] = PAPER_IMAGE_SIZE) -> nn.Module:
        """The network, its Swin built for ``image_size`` (its window sizes depend on it)."""
        if self.model in BASELINES:
            return BASELINES[self.model]()
        encoder = DualBranchEncoder(img_size=image_size)
        fusion = (AdditionFusion(encoder.channels) if self.fusion == "none"
                  else FUSIONS[self.fusion](encoder.channels, num_blocks=self.num_blocks))
        return HTMNet(encoder, fusion, FusionDecoder(encoder.channels, use_msfm=self.decoder == "msfm"))


VARIANTS: dict[str, Variant] = {
    "no_fusion": Variant("no fusion", fusion="none", num_blocks=0),  # TDCNet-like: branches added at every stage
    "bf2": Variant("BF-2", fusion="bottleneck", num_blocks=2),
    "bf4": Variant("BF-4 (HTMNet)", fusion="bottleneck", num_blocks=4, paper_params_m=11.31),
    "bf6": Variant("BF-6", fusion="bottleneck", num_blocks=6),
    "lwf2": Variant("LWF-2", fusion="layerwise", num_blocks=2),
    "lwf4": Variant("LWF", fusion="layerwise", num_blocks=4, paper_params_m=8.57),  # one block per stage
    "lwf6": Variant("LWF-6", fusion="layerwise", num_blocks=6),
    "no_fusion_no_msfm": Variant("w/o MSFM, no fusion", fusion="none", num_blocks=0, decoder="plain"),
    "raw_depth": Variant("Raw depth", model="raw_depth", fusion="none", num_blocks=0),
    "inpaint": Variant("OpenCV inpainting", model="inpaint", fusion="none", num_blocks=0),
}
