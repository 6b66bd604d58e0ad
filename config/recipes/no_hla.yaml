# Table 6, w/o HLA: an MLP on the final layer's mean-pooled state gives the guidance (same shape).
base: full.yaml
variant: {latent: mlp}
