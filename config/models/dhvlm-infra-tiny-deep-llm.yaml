# Backbone of the 17-layer tiny infrastructure model (dhvlm-infra-tiny-deep.yaml): the tiny one
# (dhvlm-infra-tiny-llm.yaml) with 16 intermediate layers, for HLA over 16 layers (Table 5).
name: dhvlm-infra-tiny-deep-llm
hidden_size: 128
num_hidden_layers: 17
num_attention_heads: 4
num_key_value_heads: 2
intermediate_size: 384
vocab_size: 1152
rope_theta: 1000000.0
rms_norm_eps: 1.0e-6
tie_word_embeddings: true
max_position_embeddings: 4096
