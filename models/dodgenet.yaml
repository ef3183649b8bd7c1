# DodgeNet (the paper's Table 2) on Kapoho Bay, the paper's 2-chip board.
#   snnc compile --config models/dodgenet.yaml
# Paths are relative to this file; command-line flags override any key here (a model file
# given on the command line replaces the network declared here).
#
# The network is declared as data (snncompiler/frontends/architecture.py), so it compiles from
# this file and the weights alone, with no Python; it is the network of dodgenet.py's build()
# (a test holds the two equal). `model: dodgenet.py` instead of `network:` compiles from the
# Python definition.
network:
  version: 1
  input_shape: [2, 128, 128]    # ON/OFF polarity channels, 128 x 128 pixels
  time: null                    # the run is the `time:` section below
  layers:                       # nn.Sequential children, by name; every layer spiking
    - {name: pool1, type: avg_pool2d, kernel_size: [4, 4], stride: [4, 4]}
    - &lif                      # Table 3 neuron (Eq. 8), Eq. 19 surrogate
      {name: pool1_lif, type: cuba_lif, current_decay: 0.75, voltage_decay: 0.96875, threshold: 0.8,
       bias_shape: null, refractory_steps: 1, tau_n: 1.0, tau_d: 1.25}
    - {name: conv1, type: conv2d, in_channels: 2, out_channels: 16, kernel_size: [3, 3],
       stride: [1, 1], padding: [1, 1], delays: true}   # per-synapse delays (the detectors')
    - {<<: *lif, name: conv1_lif}
    - {name: pool2, type: avg_pool2d, kernel_size: [2, 2], stride: [2, 2]}
    - {<<: *lif, name: pool2_lif}
    - {name: conv2, type: conv2d, in_channels: 16, out_channels: 32, kernel_size: [3, 3],
       stride: [1, 1], padding: [1, 1]}
    - {<<: *lif, name: conv2_lif}
    - {name: pool3, type: avg_pool2d, kernel_size: [2, 2], stride: [2, 2]}
    - {<<: *lif, name: pool3_lif}
    - {name: flatten, type: flatten}
    - {name: fc1, type: linear, in_features: 2048, out_features: 512}
    - {<<: *lif, name: fc1_lif}
    - {name: fc2, type: linear, in_features: 512, out_features: 2}   # left / right approach
    - {<<: *lif, name: fc2_lif}
weights: dodgenet.pt            # the motion pathway, W = 100 ms (dodgenet_w30.pt: W = 30 ms)
target: kapoho-bay
output: ../build/dodgenet-kapoho-bay
time:
  steps: 30            # the paper's shortest window, W = 30 ms at one step per millisecond
  drain_steps: null    # the latency: one per layer + each layer's longest delay (7 + 32)
  step_us: 1000
quantization:
  weight_exponent: 0   # wgtExp of every layer; >= 0 keeps every bit
partition:
  headroom: [1.0, 0.9, 0.8]   # fractions of the non-compartment limits a layer's tiles may fill
  granularity: [0, 1, 2, 3]   # how many times a layer's tiles may be halved to fill gaps
  tolerance: 0.02
