# A seconds-long CI config: the CPU LSTM shape, a few batches.
detector: lstm
name: lstm-smoke
window: {sequence_length: 500, stride: 10}
decision_period: 10
lstm: {hidden_size: 16, num_layers: 1, head_size: 16, pool: 10, reference: episode_start}
optim: {learning_rate: 0.004, batch_size: 64, max_epochs: 2, patience: 50, samples_per_epoch: 256}
augment: {impacts: true}
torch_threads: 1
