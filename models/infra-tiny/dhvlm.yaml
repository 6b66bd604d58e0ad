# DH-VLM model config (include/dh_vlm/model/dhvlm_config.h)
name: dhvlm-infra-tiny
role: infrastructure
backbone: .
tokenizer: tokenizer.json
prompt: {max_agents: 32, max_lanes: 16}
projector_hidden: 0
hla:
  layers: [0, 1, 2, 3, 4, 5, 6, 7]
  latents: 1
temporal: {window: 5, max_age: 20}
advice_max_tokens: 160
