// The autoencoder's initial weights from a seed of its own: no global
// generator state, and the same weights as the global generator seeded alike
// (what train_features had before it stopped seeding the global generator).
#include <gtest/gtest.h>

#include "models/autoencoder.hpp"

namespace pirl {
namespace {

models::AutoencoderOptions options() {
  models::AutoencoderOptions o;
  o.n = 3;
  o.k = 2;
  o.encoder = {12, 7};
  o.decoder = {6, 5};
  o.lower = {-1, 0, 0};
  o.upper = {1, 1, 2};
  return o;
}

void expect_equal(models::FeatureAutoencoder& a, models::FeatureAutoencoder& b) {
  auto pa = a->parameters(), pb = b->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;
}

TEST(AutoencoderSeed, WeightsAreTheSeededGlobalGeneratorsWithoutSeedingIt) {
  auto o = options();
  // The reference: the global generator seeded, then a construction without a seed.
  torch::manual_seed(5);
  models::FeatureAutoencoder global(o);
  // With a seed: the global generator's state does not matter ...
  torch::manual_seed(123);
  (void)torch::rand({17});
  o.seed = 5;
  models::FeatureAutoencoder local(o);
  expect_equal(global, local);
  // ... whatever it is.
  (void)torch::rand({1000});
  models::FeatureAutoencoder again(o);
  expect_equal(local, again);
  o.seed = 6;
  models::FeatureAutoencoder other(o);
  EXPECT_FALSE(torch::equal(other->parameters()[0], local->parameters()[0]));
}

}  // namespace
}  // namespace pirl
