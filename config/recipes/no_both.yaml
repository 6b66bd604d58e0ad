# Table 6, w/o both: the MLP latent on the roadside and the MLP integration on the ego.
base: full.yaml
variant: {latent: mlp, integration: mlp}
