# Paper ablation ("Decoupled Prior Encoding"): the entangled OmniVGGT pose prior instead of the
# decoupled trajectory/rig encoders.
_base_: trig_large.yaml
model:
  name: trig_large_omnivggt_prior
  prior: {type: entangled}
