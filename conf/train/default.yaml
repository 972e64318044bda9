# Our scale (README, "Training"): a far smaller network trained from scratch on 2800 images, so a
# larger step size and more epochs than the paper's lr 1e-5 x 10 epochs; 2e-3 for 30 epochs
# was the best of the few settings tried (BC on D0: mean l2 2.0 vs 2.7-3.6, 0 off-road events).
lr: 2.0e-3
beta1: 0.9            # NAdam betas[0] (the paper's "momentum")
beta2: 0.999
batch_size: 32
epochs: 30
last_batch: merge     # an epoch's remainder joins the last full batch (protocol 3); keep: its own batch (v2)
brightness: 0.4       # random brightness scale (section Data Preprocessing), training only
class_holdout: 0.2    # fraction of samples held out from the regression heads to label the class head
holdout_block: 60     # held-out samples are whole blocks of consecutive samples (no near-duplicates)
class_epochs: 20      # class head epochs on the held-out split
class_lr: 1.0e-3
device: auto          # cuda when available, else cpu
threads: 1            # torch CPU threads for training, the same for run and compare
precision: fp32       # fp32 | bf16 | auto (bf16 where the CPU has AMX/AVX512-BF16 or CUDA has bf16)
member_workers: 1     # processes training an ensemble's members (1 thread each); null: one per core
