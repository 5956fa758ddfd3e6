# A model's prediction for one tap. Predictor -> decision node on /tactip/prediction.

std_msgs/Header header        # stamp: the TapObservation's stamp
uint32 tap_id                 # the tap this prediction is for
string model_id               # which trained model produced it (file name and hash)
QuantityEstimate[] estimates  # one per predicted quantity
