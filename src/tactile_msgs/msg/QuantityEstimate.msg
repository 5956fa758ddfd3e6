# The predicted distribution of one perceived quantity, with summaries.

string name                # "position", "orientation" or "curvature"
string unit                # SI unit of the numbers below: "m", "rad", or "lroc" (log10 radius of curvature in mm)
float64 mode               # mean of the component maximising weight/sigma (the paper's approximate mode)
float64 mean               # conditional mean sum_i alpha_i mu_i
float64 std                # sqrt of the conditional variance (within- plus between-component)
float64 entropy            # H = -sum_i alpha_i log sum_j alpha_j N(mu_i; mu_j, sigma_j^2), nats
GaussianMixture mixture    # the full mixture; a point regressor sends one component
