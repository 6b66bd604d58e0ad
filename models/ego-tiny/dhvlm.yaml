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
guidance_fingerprint: 8b863ae096de4ec085d63460e7fc50099d5e28bc47a778f7a7100c26d131d41d
guidance_layers: [0, 1, 2, 3, 4, 5, 6, 7]
