"""Model tests train tiny models; keep torch to one thread (the machine is shared)."""

import torch

torch.set_num_threads(1)
