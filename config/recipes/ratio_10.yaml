# Table 5, communication ratio 10:1: guidance every 10th sweep (1 s), up to 0.9 s old. The
# age cut-off follows (older guidance trains and plans the ego-only fallback).
base: full.yaml
stage3: {ratio: 10, max_guidance_age_s: 1.0}
