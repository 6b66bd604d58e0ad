# Table 5, fused layers: HLA over 4 layers spread over the backbone's 1..L-1 (taps 1, 3, 5, 7 of
# the 9-layer tiny backbone).
base: full.yaml
variant: {layers: 4}
