# The tiny infrastructure model on a 17-layer backbone (config/recipes/hla_16layers.yaml): keys as
# dhvlm-infra-tiny.yaml; the default layer set is 8 of its 16 intermediate layers.
name: dhvlm-infra-tiny-deep
role: infrastructure
backbone: dhvlm-infra-tiny-deep-llm.yaml
tokenizer: dhvlm_tokenizer/tokenizer.json
prompt: {max_agents: 32, max_lanes: 16}
projector_hidden: 0
hla: {layers: default, latents: 1}
temporal: {window: 5, max_age: 20}
advice_max_tokens: 160
