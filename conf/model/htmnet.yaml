# HTMNet: dual-branch encoder -> fusion -> decoder, each chosen by its own config group.
_target_: htmnet.models.HTMNet
encoder: ${encoder}
fusion: ${fusion}
decoder: ${decoder}
