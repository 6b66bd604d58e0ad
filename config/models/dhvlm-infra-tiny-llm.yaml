# Backbone of the default tiny infrastructure model (dhvlm-infra-tiny.yaml): 12 layers, so
# that HLA's default layer set takes 8 of the 11 intermediate ones. Random until the training
# issue ships weights (`weights` would name them).
name: dhvlm-infra-tiny-llm
hidden_size: 256
num_hidden_layers: 12
num_attention_heads: 8
num_key_value_heads: 2
intermediate_size: 768
vocab_size: 1152
rope_theta: 1000000.0
rms_norm_eps: 1.0e-6
tie_word_embeddings: true
max_position_embeddings: 4096
