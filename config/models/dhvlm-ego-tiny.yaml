# Default tiny DH-VLM ego model (include/dh_vlm/model/dhvlm_config.h for the keys,
# scene_prompt.h and ego_model.h for the prompt layout and the two passes). Takes the guidance
# of dhvlm-infra-tiny (width 128, M = 1); guidance_fingerprint is filled in by training.
name: dhvlm-ego-tiny
role: ego
backbone: dhvlm-ego-tiny-llm.yaml
tokenizer: dhvlm_tokenizer/tokenizer.json
prompt: {max_agents: 32, max_lanes: 16}
projector_hidden: 0
idle: {heads: 4, mlp_hidden: 0, guidance_dim: 128, guidance_tokens: 1}
planner: {mlp_hidden: 0, waypoints: 10, step_s: 0.5}
activation: {x_min_m: -50, y_min_m: -50, size_x_m: 100, size_y_m: 100, resolution_m: 1.0, channels: 16, upsample_stages: 3}
guidance_fingerprint: ""
guidance_layers: []
