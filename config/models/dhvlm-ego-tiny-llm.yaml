# Backbone of the default tiny ego model (dhvlm-ego-tiny.yaml): small enough for two passes
# in the 10 Hz budget on two cores without AVX-512 (bench_dhvlm; the shape of tiny.yaml and of
# the golden folder, with this tokenizer's vocabulary). Its trained weights ship in models/ego-tiny
# (scripts/train_default_models.sh).
name: dhvlm-ego-tiny-llm
hidden_size: 128
num_hidden_layers: 4
num_attention_heads: 4
num_key_value_heads: 2
intermediate_size: 384
vocab_size: 1152
rope_theta: 1000000.0
rms_norm_eps: 1.0e-6
tie_word_embeddings: true
max_position_embeddings: 4096
