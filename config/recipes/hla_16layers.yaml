# Table 5, fused layers: HLA over 16 layers. The 9-layer tiny backbone has 8 to choose from, so
# this variant's stage 1 makes the 17-layer infrastructure model (config/models/
# dhvlm-infra-tiny-deep.yaml) instead: its stage 1 is its own (about twice the tiny one's time).
base: full.yaml
variant: {layers: 16, infra_model_config: ../models/dhvlm-infra-tiny-deep.yaml}
