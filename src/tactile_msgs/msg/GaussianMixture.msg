# A univariate Gaussian mixture p(y) = sum_i weights[i] * N(y; means[i], sigmas[i]^2).
# All three arrays have one entry per component; units are those of the enclosing QuantityEstimate.

float64[] weights   # mixture weights alpha_i, non-negative, summing to 1
float64[] means     # component means mu_i
float64[] sigmas    # component standard deviations sigma_i, positive
