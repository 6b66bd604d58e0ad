# Table 5, fused layers: HLA over the final layer alone (|S| = 1).
base: full.yaml
variant: {layers: 1}
