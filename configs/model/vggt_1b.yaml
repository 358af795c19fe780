# VGGT-1B (facebook/VGGT-1B) in VGGT mode: frame + global attention at every layer, no pose prior.
# Its state dict equals the official checkpoint's (track head excepted), so model.safetensors / model.pt
# load unchanged.
_base_: trig_large.yaml
model:
  name: vggt_1b
  schedule: vggt
  rig_layers: []
  prior: {type: none}
  backbone: {frozen: false}
