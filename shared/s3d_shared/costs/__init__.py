"""Edge-cost models behind one batched interface (see ``base.CostModel``): analytical fits and learned predictors."""
