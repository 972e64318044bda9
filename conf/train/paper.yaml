# The paper's values (section Training): Nadam, lr 1e-5, momentum 0.99, 10 epochs, batch 32.
lr: 1.0e-5
beta1: 0.99
beta2: 0.999
batch_size: 32
epochs: 10
last_batch: merge
brightness: 0.4
class_holdout: 0.2
holdout_block: 60
class_epochs: 10
class_lr: 1.0e-5
device: auto
threads: 1            # torch CPU threads for training, the same for run and compare
precision: fp32       # fp32 | bf16 | auto (bf16 where the CPU has AMX/AVX512-BF16 or CUDA has bf16)
member_workers: 1     # processes training an ensemble's members (1 thread each); null: one per core
