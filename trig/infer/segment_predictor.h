#pragma once
// What the stream runs a drive through (trig/infer/stream.h): a SegmentPredictor takes one segment (a
// clip of L timestamps) at a time, a StepPredictor one timestamp at a time (the causal step path).
// Today's model behind each, and the oracles of the tests, implement these.

#include <c10/core/Device.h>

#include <cstdint>
#include <memory>
#include <string>

#include "trig/data/scene.h"
#include "trig/infer/predict.h"
#include "trig/infer/prediction.h"
#include "trig/model/trig_model.h"

namespace trig::infer {

// Whether a predictor takes a prior at all; with one (full or rig) its outputs are in metres, else in
// a per-segment normalised unit.
class PriorCapable {
 public:
  virtual ~PriorCapable() = default;
  virtual bool has_prior() const = 0;
  bool metric(PriorMode prior) const { return prior != PriorMode::kNone && has_prior(); }
};

// One segment (a clip of L timestamps) -> its prediction in the segment's reference frame (camera 0 at
// its first timestamp), as predict_clip gives it.
class SegmentPredictor : public PriorCapable {
 public:
  virtual ClipPrediction predict(const data::Clip& segment, PriorMode prior) = 0;
};

// Today's (non-causal) model through infer::predict_clip.
class ModelPredictor : public SegmentPredictor {
 public:
  // bf16: the forward under CUDA bf16 autocast (outputs are float32).
  ModelPredictor(model::TrigModel& net, std::string points, c10::Device device, bool bf16 = false);
  ClipPrediction predict(const data::Clip& segment, PriorMode prior) override;
  bool has_prior() const override { return model_takes_prior(net_); }

 private:
  model::TrigModel& net_;
  std::string points_;
  c10::Device device_;
  bool bf16_;
};

// One causal segment: its timestamps in order, each predicted as it arrives.
class StepSession {
 public:
  virtual ~StepSession() = default;
  // One timestamp (a clip of T = 1) -> its prediction (T = 1) in the segment's reference frame, camera 0
  // at the segment's first timestamp.
  virtual ClipPrediction step(const data::Clip& timestamp) = 0;
  virtual int64_t cache_bytes() const { return 0; }
};

class StepPredictor : public PriorCapable {
 public:
  virtual std::unique_ptr<StepSession> begin(PriorMode prior) = 0;
  virtual int64_t window() const { return -1; }  // K, for the reports
};

// A causal model's step path (TrigModel::step). A model without model.causal.enabled is refused with
// an error naming --stream-mode.
class CausalModelPredictor : public StepPredictor {
 public:
  CausalModelPredictor(model::TrigModel& net, std::string points, c10::Device device, bool bf16 = false);
  std::unique_ptr<StepSession> begin(PriorMode prior) override;
  bool has_prior() const override { return model_takes_prior(net_); }
  int64_t window() const override;

 private:
  model::TrigModel& net_;
  std::string points_;
  c10::Device device_;
  bool bf16_;
};

}  // namespace trig::infer
