<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="dmpc_pitch loop" containers="1">
   <Container>
    <DockSplitter orientation="-" count="3" sizes="0.333333;0.333333;0.333333">
     <DockArea name="Pitch vs reference [rad]">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-1" top="1"/>
       <limitY/>
       <curve name="/pitch/true/data" color="#1f77b4"/>
       <curve name="/pitch/reference/data" color="#000000"/>
      </plot>
     </DockArea>
     <DockArea name="Fin command vs deflection [rad] (limit +-0.05)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-0.06" top="0.06"/>
       <limitY min="-0.06" max="0.06"/>
       <curve name="/fin/command/data" color="#d62728"/>
       <curve name="/fin/deflection/data" color="#ff7f0e"/>
       <curve name="fin limit +0.05" color="#7f7f7f"/>
       <curve name="fin limit -0.05" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="Pitch rate [rad/s] (nose-up positive; Imu: -angular_velocity.y)">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-1" top="1"/>
       <limitY/>
       <curve name="/pitch_rate/true/data" color="#2ca02c"/>
       <curve name="/imu/angular_velocity/y" color="#9467bd"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="false"/>
   <selected_topics value="/fin/command;/fin/deflection;/imu;/pitch/reference;/pitch/true;/pitch_rate/true"/>
  </plugin>
 </Plugins>
 <customMathEquations>
  <snippet name="fin limit +0.05">
   <global></global>
   <function>return 0.05</function>
   <linked_source>/fin/command/data</linked_source>
  </snippet>
  <snippet name="fin limit -0.05">
   <global></global>
   <function>return -0.05</function>
   <linked_source>/fin/command/data</linked_source>
  </snippet>
 </customMathEquations>
 <snippets/>
</root>
