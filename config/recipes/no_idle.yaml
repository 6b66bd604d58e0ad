# Table 6, w/o IDLE: the ego adds an MLP of [pass-1 state, guidance] to each pass-1 state.
base: full.yaml
variant: {integration: mlp}
