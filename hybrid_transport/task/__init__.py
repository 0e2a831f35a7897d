"""The cooperative transport task: the batched Dec-POMDP environment, its observations, rewards and outcomes, and
its adapters to the MARL ecosystem's APIs."""
