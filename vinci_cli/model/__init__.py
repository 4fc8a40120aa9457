"""The model wing: Sketch-RNN (network, sampling, scoring), sketch-rnn-js import/export, the
model store and pre-training. It imports only ``sketch/`` and the leaves."""
