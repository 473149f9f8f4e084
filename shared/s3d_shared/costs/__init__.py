"""Edge-cost models behind one batched interface (``base.EdgeCostModel``): analytical fits and learned predictors."""
