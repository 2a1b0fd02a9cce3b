# On-policy SAIL (Algorithm 1); paper values for the racetrack.
name: sail
gamma: 1.0             # 1.0: eq. 5; < 1: eq. 6
td_lr: 0.1             # plain SGD per transition for f_w
td_lr_decay: 1.0       # multiply td_lr by this every iteration
policy_lr: 0.01        # RMSprop for the policy
state_coef: 1.0        # weight of the state term
prior_weight: 0.0      # Gaussian prior precision (weight decay)
mu_mode: batch         # batch | ema
mu_decay: 0.99
first_state: wrap      # wrap | none (see StateDistGradLoss)
init_logit_scale: 10.0 # supervised start: this logit on the demonstrated action (5 starts far below supervised)
