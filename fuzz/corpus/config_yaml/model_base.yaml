_base_: trig_large.yaml
model:
  name: small
  depth: 8
