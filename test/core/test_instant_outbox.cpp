// InstantOutbox: a worker's outputs of one instant go out together, when it moves on or runs dry.
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "transfusion_pose/instant_outbox.h"

using transfusion_pose::InstantOutbox;

TEST(InstantOutbox, TheInstantsOutputsGoOutTogetherWhenTheWorkerMovesOn) {
  std::vector<std::string> sent;
  InstantOutbox<std::string> box(0.005, [&](std::string& s) { sent.push_back(s); });
  box.begin(1.000);  // pair 0 at the instant
  box.hold("cam1@1.000");
  box.hold("cam3@1.000");
  box.begin(1.002);  // pair 1 at the same instant (within 5 ms): nothing out yet
  box.hold("cam2@1.002");
  box.hold("cam4@1.002");
  EXPECT_TRUE(sent.empty());
  EXPECT_EQ(box.held(), 4u);
  box.begin(1.100);  // the next instant: the first one's four views, in order
  EXPECT_EQ(sent,
            (std::vector<std::string>{"cam1@1.000", "cam3@1.000", "cam2@1.002", "cam4@1.002"}));
  box.hold("cam1@1.100");
  EXPECT_EQ(sent.size(), 4u);
  box.flush();  // nothing else to take: out at once, not at the next set
  EXPECT_EQ(sent.back(), "cam1@1.100");
  EXPECT_EQ(box.held(), 0u);
  box.flush();  // nothing held: nothing sent twice
  EXPECT_EQ(sent.size(), 5u);
}

TEST(InstantOutbox, ATimeJumpBackIsAnotherInstant) {
  std::vector<std::string> sent;
  InstantOutbox<std::string> box(0.005, [&](std::string& s) { sent.push_back(s); });
  box.begin(5.0);
  box.hold("late");
  box.begin(1.0);  // a bag loop: the old instant goes out before the new timeline's
  EXPECT_EQ(sent, std::vector<std::string>{"late"});
}

TEST(InstantOutbox, AFailingSendLosesOnlyItsOwnOutput) {
  std::vector<std::string> sent;
  InstantOutbox<std::string> box(0.005, [&](std::string& s) {
    if (s == "bad") throw std::runtime_error("publish failed");
    sent.push_back(s);
  });
  box.begin(1.0);
  box.hold("bad");
  box.hold("good");
  EXPECT_THROW(box.flush(), std::runtime_error);
  EXPECT_EQ(sent, std::vector<std::string>{"good"});
  EXPECT_EQ(box.held(), 0u);  // nothing is sent again with the next instant
  box.begin(2.0);
  box.hold("next");
  box.flush();
  EXPECT_EQ(sent, (std::vector<std::string>{"good", "next"}));
}

TEST(InstantOutbox, BadOptionsAreRefused) {
  EXPECT_THROW(InstantOutbox<int>(-1.0, [](int&) {}), std::invalid_argument);
  EXPECT_THROW(InstantOutbox<int>(0.005, nullptr), std::invalid_argument);
}
