"""Host drivers of the device integrators (kernels/integrators/*.cl)."""
