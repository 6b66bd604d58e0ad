# Default tiny DH-VLM infrastructure model (include/dh_vlm/model/dhvlm_config.h for the keys,
# scene_prompt.h for the prompt layout). Constructible with random backbone and heads
# (bench_dhvlm --infra-arch tiny --random-weights); its trained weights ship in
# models/infra-tiny (scripts/train_default_models.sh).
name: dhvlm-infra-tiny
role: infrastructure
backbone: dhvlm-infra-tiny-llm.yaml
tokenizer: dhvlm_tokenizer/tokenizer.json
prompt: {max_agents: 32, max_lanes: 16}
projector_hidden: 0
# Taps (0-based; paper layer l = tap l - 1): default = 8 taps spread evenly over paper layers
# 1..L-1; with this 9-layer backbone that is every intermediate layer, taps 0..7.
hla: {layers: default, latents: 1}
temporal: {window: 5, max_age: 20}
advice_max_tokens: 160
