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
guidance_fingerprint: 288280b5449ea376454c8d62e1de42b26fb887a9b9c24869a300282e489a7be5
guidance_layers: [0, 1, 2, 3, 4, 5, 6, 7]
