# Tiny Qwen2-architecture engine shape (same shapes as the golden folder
# test/data/golden/qwen2-tiny): the engine's tests and `bench_llm --arch tiny`. The DH-VLM tiny
# models have their own backbones (dhvlm-infra-tiny-llm.yaml, dhvlm-ego-tiny-llm.yaml).
# `weights` (optional) names a Hugging Face folder, relative to this file.
name: tiny
hidden_size: 128
num_hidden_layers: 4
num_attention_heads: 4
num_key_value_heads: 2
intermediate_size: 384
vocab_size: 2048
rope_theta: 1000000.0
rms_norm_eps: 1.0e-6
tie_word_embeddings: true
max_position_embeddings: 32768
