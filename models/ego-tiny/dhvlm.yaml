# DH-VLM model config (include/dh_vlm/model/dhvlm_config.h)
name: dhvlm-ego-tiny
role: ego
backbone: .
tokenizer: tokenizer.json
prompt: {max_agents: 32, max_lanes: 16}
projector_hidden: 0
idle: {heads: 4, mlp_hidden: 0, guidance_dim: 128, guidance_tokens: 1}
planner: {mlp_hidden: 0, waypoints: 10, step_s: 0.5}
activation: {x_min_m: -50, y_min_m: -50, size_x_m: 100, size_y_m: 100, resolution_m: 1, channels: 16, upsample_stages: 3}
guidance_fingerprint: fa3863ecb45f29d57b342afb43fa5aadfd6cf107d5bf2d6da3c391303102969b
guidance_layers: [0, 1, 2, 3, 4, 5, 6, 7]
