"""CPU-trainable perception models: slot attention, the affordance head, VAEs, backbones.

Every model returns everything the recorder logs as a NamedTuple, and is built by name
through `pipelines.models.registry.make_model`.
"""
