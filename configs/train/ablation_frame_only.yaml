# Ablation (paper, Tables "Ablation studies"): the paper recipe with the model of
# configs/model/ablation_frame_only.yaml. The model file (and its trig_large base) is merged last, so the
# recipe's model settings are restated.
_base_: [paper_mix.yaml, ../model/ablation_frame_only.yaml]
model:
  prior: {dropout: 0.1}
  checkpoint_activations: true
