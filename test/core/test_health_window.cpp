// HealthWindow: growth over the last window only, and when the window counts as full.
#include <gtest/gtest.h>

#include "transfusion_pose/health_window.h"

using transfusion_pose::HealthWindow;

TEST(HealthWindow, GrowthOverTheLastWindowOnly) {
  HealthWindow<2> w(10.0);
  bool full = true;
  EXPECT_EQ(w.update(0.0, {0, 0}, &full), (HealthWindow<2>::Totals{0, 0}));
  EXPECT_FALSE(full);
  for (int t = 1; t <= 20; ++t) w.update(t, {uint64_t(5 * t), uint64_t(t < 8 ? t : 7)}, &full);
  // Over seconds 10..20: the first total grew by 5/s, the second stopped at t = 7.
  EXPECT_TRUE(full);
  const auto growth = w.update(21.0, {105, 7}, &full);
  EXPECT_EQ(growth[0], 50u);
  EXPECT_EQ(growth[1], 0u);
}
